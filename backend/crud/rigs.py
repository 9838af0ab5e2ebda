"""Lab-set rig limits: stored per rig name, merged into a run's spec when an engine claims it."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.crud.audit import audit
from backend.crud.errors import Invalid, NotFound
from backend.models import Rig, RigLimit
from rt_engine.safety import Limits, LimitsError

__all__ = ["list_rigs", "set_limits", "delete_limits", "merged_limits", "tighter_limits", "validate_limits",
           "hard_limits"]

# the one lower bound among the limits: tighter means higher
_LOWER_BOUNDS = {"voltage_min"}


def validate_limits(limits: dict, loc: tuple = ("body", "limits")) -> dict:
    """Checked by the engine's own Limits type (names the field, ``loc + (key,)``): unknown keys,
    non-finite or non-positive values are refused; hard limits are the engine's to enforce at
    claim time. Returns the limits with sorted keys."""
    try:
        Limits.from_dict(limits)
    except LimitsError as exc:
        msg = str(exc)
        field = msg.split(":", 1)[0].removeprefix("limits.")
        raise Invalid((*loc, field), msg.split(":", 1)[-1].strip() or msg) from None
    return {k: limits[k] for k in sorted(limits)}


def list_rigs(session: Session) -> list[dict]:
    """Every rig an engine advertises or an admin has set limits for; ``hard_limits`` as a run on
    the rig gets them (`hard_limits`: the tightest over the engines advertising it)."""
    out: dict[str, dict] = {}
    for rig in session.scalars(select(Rig).order_by(Rig.name, Rig.id)):
        r = out.setdefault(rig.name, {"name": rig.name, "kind": rig.kind, "hardware": rig.hardware,
                                      "engine_ids": [], "hard_limits": hard_limits(session, rig.name),
                                      "lab_limits": {}, "updated_by": None, "updated_at": None})
        r["engine_ids"].append(rig.engine_id)
    for lim in session.scalars(select(RigLimit)):
        r = out.setdefault(lim.rig_name, {"name": lim.rig_name, "kind": None, "hardware": None,
                                          "engine_ids": [], "hard_limits": {}, "lab_limits": {},
                                          "updated_by": None, "updated_at": None})
        r.update(lab_limits=lim.limits, updated_by=lim.updated_by, updated_at=lim.updated_at)
    return [out[k] for k in sorted(out)]


def set_limits(session: Session, rig_name: str, limits: dict, actor: str, user_id: int | None) -> RigLimit:
    clean = validate_limits(limits)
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


def tighter_limits(limits: dict | None, tighter: dict | None) -> dict:
    """``limits`` tightened by ``tighter``, key by key: the tighter of the two values (the higher
    for ``voltage_min``, the lower otherwise); a key only one side has keeps that side's value."""
    merged = dict(limits or {})
    for key, other in (tighter or {}).items():
        mine = merged.get(key)
        if not isinstance(mine, int | float) or isinstance(mine, bool):
            merged[key] = other
        else:
            merged[key] = max(mine, other) if key in _LOWER_BOUNDS else min(mine, other)
    return merged


def merged_limits(session: Session, rig_name: str, spec_limits: dict | None) -> dict:
    """The experiment's limit overrides tightened by the lab-set ones (tighter of the two)."""
    row = session.get(RigLimit, rig_name)
    return tighter_limits(spec_limits, row.limits if row is not None else {})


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
        out = tighter_limits(out, usable)
    return {**Limits().to_dict(), **out}
