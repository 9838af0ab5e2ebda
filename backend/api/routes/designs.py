"""QFT designs: evaluate (no storing, for interactive dragging), save, read, export.

The toolbox call (with the monotonic clock, one evaluation at a time) is
`backend.crud.designs.evaluate`; a description it refuses is 422 naming the field, and so is a
search option beyond the caps of `backend.schemas.lab.SEARCH_CAPS`.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query
from fastapi.responses import PlainTextResponse, StreamingResponse

from backend.api.deps import CurrentUser, IdPath, OperatorDep, SessionDep
from backend.crud.designs import create_design, evaluate, export_text, get_design, list_designs
from backend.crud.errors import Invalid
from backend.schemas.lab import DesignCreate, DesignEvaluate, DesignExport, DesignPublic, DesignsPublic

router = APIRouter(prefix="/designs", tags=["designs"])


@router.post("/evaluate")
def evaluate_only(p: OperatorDep, body: DesignEvaluate) -> dict:
    """Evaluate a design description without storing it (``parts: "analysis"``: the controller's
    analysis only — the browser's payload per edit once it holds the bounds)."""
    result, _ = evaluate(body.description, body.auto, body.parts)
    return result


@router.post("", response_model=DesignPublic, status_code=201)
def create(session: SessionDep, p: OperatorDep, body: DesignCreate):
    return create_design(session, body.name, body.description, body.auto, p.actor, p.user_id)


@router.get("", response_model=DesignsPublic)
def read_designs(session: SessionDep, p: CurrentUser, skip: int = Query(0, ge=0, le=10**9),
                 limit: int = Query(100, ge=1, le=1000)):
    rows, count = list_designs(session, skip, limit)
    return DesignsPublic(data=[DesignPublic.model_validate(r) for r in rows], count=count)


@router.get("/{design_id}", response_model=DesignPublic)
def read_design(session: SessionDep, p: CurrentUser, design_id: IdPath):
    return get_design(session, design_id)


def _export(controller, fmt: str, name: str) -> PlainTextResponse:
    text, filename = export_text(controller, fmt, name)
    return PlainTextResponse(text, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.post("/export", response_class=StreamingResponse,   # errors stay documented as JSON
             responses={200: {"content": {"text/plain": {}}}})
def export_unsaved(p: CurrentUser, body: DesignExport):
    """A controller (as a design result gives it) as a python-control snippet, MATLAB text or JSON."""
    return _export(body.controller, body.format, body.name)


@router.get("/{design_id}/export", response_class=StreamingResponse,
            responses={200: {"content": {"text/plain": {}}}})
def export_saved(session: SessionDep, p: CurrentUser, design_id: IdPath,
                 format: Literal["python", "matlab", "json"] = "python"):   # noqa: A002 - the query name
    """A saved design's controller as text (G = 0 exports as the zero transfer function)."""
    row = get_design(session, design_id)
    ctrl = (row.result or {}).get("controller")
    if ctrl is None:
        raise Invalid(("path", "design_id"), f"design {design_id} has no controller to export")
    return _export(ctrl, format, row.name)
