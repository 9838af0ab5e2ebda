"""Notes and tags of runs and experiments: who may edit them, and the audited edit."""

from __future__ import annotations

from sqlalchemy.orm import Session

from backend.crud.audit import audit
from backend.crud.errors import Forbidden, NotFound
from backend.crud.users import Principal
from backend.models import Experiment, Role, Run


def may_annotate(p: Principal, created_by: int | None) -> bool:
    """Operators and admins (with the operate scope), and whoever submitted the run/experiment."""
    if p.user is None:
        return False
    if Role[p.user.role] >= Role["operator"] and "operate" in p.scopes:
        return True
    return created_by is not None and created_by == p.user_id


def annotate(session: Session, kind: str, obj_id: int, notes: str | None, tags: list[str] | None,
             p: Principal) -> Run | Experiment:
    """Set the notes and/or tags of a run (``kind="run"``) or an experiment; audited with the
    old and new values. Fields left None are kept."""
    model = Run if kind == "run" else Experiment
    obj = session.get(model, obj_id)
    # someone who may edit only what they submitted learns nothing of others' ids: 403 either way
    if obj is None and may_annotate(p, None):
        raise NotFound(f"{kind} {obj_id} not found")
    if obj is None or not may_annotate(p, obj.created_by):
        raise Forbidden(f"only an operator, an admin or the submitter may edit the notes and tags of "
                        f"{kind} {obj_id}")
    detail = {}
    if notes is not None and notes != obj.notes:
        detail["notes"] = {"old": obj.notes, "new": notes}
        obj.notes = notes
    if tags is not None and tags != list(obj.tags or []):
        detail["tags"] = {"old": list(obj.tags or []), "new": tags}
        obj.tags = tags
    if detail:
        audit(session, p.actor, f"{kind}.annotate", f"{kind}:{obj_id}", detail, p.user_id)
        session.commit()
    session.refresh(obj)
    return obj
