"""Lab-set rig limits: stored per rig name, merged into a run's spec when an engine claims it."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.crud.audit import audit
from backend.crud.errors import Invalid, NotFound
from backend.models import Rig, RigLimit
from rt_engine.safety import Limits, LimitsError

__all__ = ["list_rigs", "set_limits", "delete_limits", "merged_limits"]

# the one lower bound among the limits: tighter means higher
_LOWER_BOUNDS = {"voltage_min"}


def _validate(limits: dict) -> dict:
    """Checked by the engine's own Limits type (names the field): unknown keys, non-finite or
    non-positive values are refused; hard limits are the engine's to enforce at claim time."""
    try:
        Limits.from_dict(limits)
    except LimitsError as exc:
        msg = str(exc)
        field = msg.split(":", 1)[0].removeprefix("limits.")
        raise Invalid(("body", "limits", field), msg.split(":", 1)[-1].strip() or msg) from None
    return {k: limits[k] for k in sorted(limits)}


def list_rigs(session: Session) -> list[dict]:
    """Every rig an engine advertises or an admin has set limits for."""
    out: dict[str, dict] = {}
    for rig in session.scalars(select(Rig).order_by(Rig.name, Rig.id)):
        r = out.setdefault(rig.name, {"name": rig.name, "kind": rig.kind, "hardware": rig.hardware,
                                      "engine_ids": [], "hard_limits": rig.limits, "lab_limits": {},
                                      "updated_by": None, "updated_at": None})
        r["engine_ids"].append(rig.engine_id)
    for lim in session.scalars(select(RigLimit)):
        r = out.setdefault(lim.rig_name, {"name": lim.rig_name, "kind": None, "hardware": None,
                                          "engine_ids": [], "hard_limits": {}, "lab_limits": {},
                                          "updated_by": None, "updated_at": None})
        r.update(lab_limits=lim.limits, updated_by=lim.updated_by, updated_at=lim.updated_at)
    return [out[k] for k in sorted(out)]


def set_limits(session: Session, rig_name: str, limits: dict, actor: str, user_id: int | None) -> RigLimit:
    clean = _validate(limits)
    row = session.get(RigLimit, rig_name)
    if row is None:
        row = RigLimit(rig_name=rig_name)
        session.add(row)
    row.limits, row.updated_by = clean, actor
    from backend.core.db import utcnow

    row.updated_at = utcnow()
    audit(session, actor, "rig.limits.set", f"rig:{rig_name}", clean, user_id)
    session.commit()
    return row


def delete_limits(session: Session, rig_name: str, actor: str, user_id: int | None) -> None:
    row = session.get(RigLimit, rig_name)
    if row is None:
        raise NotFound(f"rig {rig_name!r} has no lab-set limits")
    session.delete(row)
    audit(session, actor, "rig.limits.delete", f"rig:{rig_name}", {}, user_id)
    session.commit()


def merged_limits(session: Session, rig_name: str, spec_limits: dict | None) -> dict:
    """The experiment's limit overrides tightened by the lab-set ones (tighter of the two)."""
    merged = dict(spec_limits or {})
    row = session.get(RigLimit, rig_name)
    for key, lab in (row.limits if row is not None else {}).items():
        mine = merged.get(key)
        if not isinstance(mine, int | float) or isinstance(mine, bool):
            merged[key] = lab
        else:
            merged[key] = max(mine, lab) if key in _LOWER_BOUNDS else min(mine, lab)
    return merged
