"""QFT designs: evaluate a description with the toolbox (docs/qft.md), store the result, read it.

The toolbox is ``rt_engine.core.qft.evaluate_design(description, clock) -> dict``. The backend
passes it the monotonic clock, so ``auto.time_limit_s`` / ``auto_prefilter.time_limit_s`` bound
a web request's searches (without a clock the pure core only has ``maxiter`` to stop them).

The core keeps a process-wide cache of controller-independent evaluators (an ``OrderedDict``
with LRU eviction, not safe to mutate from several threads at once); route handlers run in a
thread pool, so evaluations in this process take turns (`_TOOLBOX_LOCK`). The searches are
CPU-bound under the GIL anyway; the schema caps (``backend.schemas.lab.SEARCH_CAPS``) bound how
long one turn can be.
"""

from __future__ import annotations

import threading
import time

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.crud.audit import audit
from backend.crud.errors import Invalid, NotFound
from backend.models import Design
from backend.schemas.experiments import tf_to_json

__all__ = ["evaluate", "create_design", "list_designs", "get_design", "export_text"]

_TOOLBOX_LOCK = threading.Lock()


def evaluate(description: dict, auto: bool, parts: str = "all",
             clock=time.monotonic) -> tuple[dict, dict | None]:
    """Run the toolbox; returns (result, controller_tf or None: runs take delay-free TFs only).

    Raises
    ------
    Invalid
        The toolbox refused the description (its message names the field).
    """
    from rt_engine.core.qft import evaluate_design

    desc = dict(description)
    if auto:
        desc["auto"] = True
    try:
        with _TOOLBOX_LOCK:
            result = evaluate_design(desc, clock=clock, parts=parts)
    except (ValueError, TypeError, KeyError, ArithmeticError) as exc:
        raise Invalid(("body", "description"), str(exc) or type(exc).__name__) from None
    ctrl = result.get("controller") if isinstance(result, dict) else None
    tf = None
    # G = 0 (no feedback needed) is saved as what it is, with no controller for a run
    if isinstance(ctrl, dict) and ctrl.get("gain") and not ctrl.get("delay"):
        try:
            tf = tf_to_json(ctrl)
        except (ValueError, TypeError, KeyError):
            tf = None
    return result, tf


def create_design(session: Session, name: str, description: dict, auto: bool, actor: str,
                  user_id: int | None) -> Design:
    """Evaluate and store a design (its result and, if any, the controller TF runs can use)."""
    result, tf = evaluate(description, auto)
    row = Design(name=name, auto=auto, description=description, result=result, controller_tf=tf,
                 created_by=user_id)
    session.add(row)
    session.flush()
    audit(session, actor, "design.create", f"design:{row.id}", {"name": row.name}, user_id)
    session.commit()
    return row


def list_designs(session: Session, skip: int = 0, limit: int = 100) -> tuple[list[Design], int]:
    rows = session.scalars(select(Design).order_by(Design.id.desc()).offset(skip).limit(limit)).all()
    return list(rows), session.scalar(select(func.count()).select_from(Design))


def get_design(session: Session, design_id: int) -> Design:
    row = session.get(Design, design_id)
    if row is None:
        raise NotFound(f"design {design_id} not found")
    return row


_EXT = {"python": "py", "matlab": "m", "json": "json"}


def export_text(controller, fmt: str, name: str) -> tuple[str, str]:
    """A controller as text in `fmt` (python / matlab / json) and a safe file name for it."""
    from rt_engine.core.qft.export import export_controller

    try:
        text = export_controller(controller, fmt)
    except (ValueError, TypeError) as exc:
        raise Invalid(("body", "controller"), str(exc)) from None
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)[:60] or "design"
    return text, f"{safe}.{_EXT[fmt]}"
