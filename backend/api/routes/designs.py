"""QFT designs: evaluate (no storing, for interactive dragging), save, read.

The toolbox is ``rt_engine.qft.evaluate_design(description) -> dict`` (see docs/qft.md); a
ValueError from it is bad input (422).
"""

from __future__ import annotations

from fastapi import APIRouter, Query
from sqlalchemy import func, select

from backend.api.deps import CurrentUser, IdPath, OperatorDep, SessionDep
from backend.crud.audit import audit
from backend.crud.errors import Invalid, NotFound
from backend.models import Design
from backend.schemas.experiments import tf_to_json
from backend.schemas.lab import DesignCreate, DesignEvaluate, DesignPublic, DesignsPublic

router = APIRouter(prefix="/designs", tags=["designs"])


def evaluate(description: dict, auto: bool) -> tuple[dict, dict | None]:
    """Run the toolbox; returns (result, controller_tf or None)."""
    from rt_engine.qft import evaluate_design

    desc = dict(description)
    if auto:
        desc["auto"] = True
    try:
        result = evaluate_design(desc)
    except (ValueError, TypeError, KeyError, ArithmeticError) as exc:
        raise Invalid(("body", "description"), str(exc) or type(exc).__name__) from None
    ctrl = result.get("controller") if isinstance(result, dict) else None
    tf = None
    if isinstance(ctrl, dict) and "gain" in ctrl and not ctrl.get("delay"):   # runs take delay-free TFs
        try:
            tf = tf_to_json(ctrl)
        except (ValueError, TypeError, KeyError):
            tf = None
    return result, tf


@router.post("/evaluate")
def evaluate_only(p: OperatorDep, body: DesignEvaluate) -> dict:
    """Evaluate a design description without storing it."""
    result, _ = evaluate(body.description, body.auto)
    return result


@router.post("", response_model=DesignPublic, status_code=201)
def create(session: SessionDep, p: OperatorDep, body: DesignCreate):
    result, tf = evaluate(body.description, body.auto)
    row = Design(name=body.name, auto=body.auto, description=body.description, result=result,
                 controller_tf=tf, created_by=p.user_id)
    session.add(row)
    session.flush()
    audit(session, p.actor, "design.create", f"design:{row.id}", {"name": row.name}, p.user_id)
    session.commit()
    return row


@router.get("", response_model=DesignsPublic)
def read_designs(session: SessionDep, p: CurrentUser, skip: int = Query(0, ge=0, le=10**9),
                 limit: int = Query(100, ge=1, le=1000)):
    rows = session.scalars(select(Design).order_by(Design.id.desc()).offset(skip).limit(limit)).all()
    return DesignsPublic(data=[DesignPublic.model_validate(r) for r in rows],
                         count=session.scalar(select(func.count()).select_from(Design)))


@router.get("/{design_id}", response_model=DesignPublic)
def read_design(session: SessionDep, p: CurrentUser, design_id: IdPath):
    row = session.get(Design, design_id)
    if row is None:
        raise NotFound(f"design {design_id} not found")
    return row
