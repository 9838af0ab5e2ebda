"""Lab-set rig limits (stored per rig name, merged into a run's spec when an engine claims it) and
per-rig settings (the two-person rule, applied at claim by `backend.crud.queue.claim_gate`)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Invalid, NotFound
from backend.models import Rig, RigLimit, RigSetting
from rt_engine.core.safety import Limits, LimitsError, tightest_limits

__all__ = ["list_rigs", "set_limits", "delete_limits", "merged_limits", "validate_limits", "hard_limits",
           "lab_limits", "set_settings", "two_person"]


def validate_limits(limits: dict) -> dict:
    """Checked by the engine's own Limits type (a 422 at ``body.limits.<key>``, the error's own
    location): unknown keys, non-finite or non-positive values are refused; hard limits are the
    engine's to enforce at claim time. Returns the limits with sorted keys."""
    try:
        Limits.from_dict(limits)
    except LimitsError as exc:   # loc ("limits", key)
        raise Invalid.of(exc) from None
    return {k: limits[k] for k in sorted(limits)}


def list_rigs(session: Session) -> list[dict]:
    """Every rig an engine advertises or an admin has set limits for; ``hard_limits`` as a run on
    the rig gets them (`hard_limits`: the tightest over the engines advertising it), and
    ``effective_limits``: those tightened by the lab's (the ceilings of a run's own overrides)."""
    out: dict[str, dict] = {}
    for rig in session.scalars(select(Rig).order_by(Rig.name, Rig.id)):
        r = out.setdefault(rig.name, {"name": rig.name, "kind": rig.kind, "hardware": rig.hardware,
                                      "engine_ids": [], "hard_limits": hard_limits(session, rig.name),
                                      "lab_limits": {}, "updated_by": None, "updated_at": None,
                                      "two_person": False})
        r["engine_ids"].append(rig.engine_id)
    for lim in session.scalars(select(RigLimit)):
        r = out.setdefault(lim.rig_name, {"name": lim.rig_name, "kind": None, "hardware": None,
                                          "engine_ids": [], "hard_limits": {}, "lab_limits": {},
                                          "updated_by": None, "updated_at": None, "two_person": False})
        r.update(lab_limits=lim.limits, updated_by=lim.updated_by, updated_at=lim.updated_at)
    for st in session.scalars(select(RigSetting).where(RigSetting.two_person.is_(True))):
        out.setdefault(st.rig_name, {"name": st.rig_name, "kind": None, "hardware": None, "engine_ids": [],
                                     "hard_limits": {}, "lab_limits": {}, "updated_by": None,
                                     "updated_at": None})["two_person"] = True
    for r in out.values():   # the ceilings a run's overrides must stay under
        r["effective_limits"] = tightest_limits(r["hard_limits"], r["lab_limits"])
    return [out[k] for k in sorted(out)]


def set_limits(session: Session, rig_name: str, limits: dict, actor: str, user_id: int | None) -> RigLimit:
    clean = validate_limits(limits)
    row = session.get(RigLimit, rig_name)
    if row is None:
        row = RigLimit(rig_name=rig_name)
        session.add(row)
    row.limits, row.updated_by = clean, actor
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


def set_settings(session: Session, rig_name: str, two_person: bool, actor: str,
                 user_id: int | None) -> RigSetting:
    """Set a rig's settings (audited ``rig.settings.set``)."""
    row = session.get(RigSetting, rig_name)
    if row is None:
        row = RigSetting(rig_name=rig_name)
        session.add(row)
    row.two_person, row.updated_by, row.updated_at = two_person, actor, utcnow()
    audit(session, actor, "rig.settings.set", f"rig:{rig_name}", {"two_person": two_person}, user_id)
    session.commit()
    return row


def two_person(session: Session, rig_name: str) -> bool:
    row = session.get(RigSetting, rig_name)
    return bool(row and row.two_person)


def lab_limits(session: Session, rig_name: str) -> dict:
    """The lab-set limits of a rig ({} if none)."""
    row = session.get(RigLimit, rig_name)
    return row.limits if row is not None else {}


def merged_limits(session: Session, rig_name: str, spec_limits: dict | None) -> dict:
    """The experiment's limit overrides tightened by the lab-set ones: what the claim hands the
    engine (which bounds them by the rig's hard limits)."""
    return tightest_limits(spec_limits, lab_limits(session, rig_name))


def hard_limits(session: Session, rig_name: str) -> dict:
    """The rig's hard limits as every engine advertising it reports them (the tightest over the
    engines: any of them may claim the run), over `Limits` defaults for a key none advertises.
    Advertised keys `Limits` does not know, or values it refuses, are ignored."""
    out: dict = {}
    for adv in session.scalars(select(Rig.limits).where(Rig.name == rig_name)):
        usable = {}
        for key, value in (adv if isinstance(adv, dict) else {}).items():
            try:
                Limits().tightened({key: value}, check_hard=False)
            except (ValueError, OverflowError):   # LimitsError, or an integer beyond float range
                continue
            usable[key] = value
        out = tightest_limits(out, usable)
    return {**Limits().to_dict(), **out}
