"""Rigs, their limits and settings: engines advertise rigs (with their hard limits); an admin sets
the lab's own limits per rig, which every run on that rig gets (tighter of those and its own),
and the rig's settings (the two-person rule for its hardware runs)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response

from backend.api.deps import AdminDep, CurrentUser, SessionDep
from backend.crud import rigs as crud
from backend.schemas.lab import (
    RigLimitsPublic,
    RigLimitsUpdate,
    RigSettingsPublic,
    RigSettingsUpdate,
    RigsPublic,
)

router = APIRouter(prefix="/rigs", tags=["rigs"])
RigName = Annotated[str, Path(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.-]+$")]


@router.get("", response_model=RigsPublic)
def read_rigs(session: SessionDep, p: CurrentUser):
    data = crud.list_rigs(session)
    return RigsPublic(data=data, count=len(data))


@router.put("/{rig_name}/limits", response_model=RigLimitsPublic)
def set_rig_limits(session: SessionDep, p: AdminDep, rig_name: RigName, body: RigLimitsUpdate):
    row = crud.set_limits(session, rig_name, body.limits, p.actor, p.user_id)
    return RigLimitsPublic(name=row.rig_name, lab_limits=row.limits, updated_by=row.updated_by,
                           updated_at=row.updated_at)


@router.delete("/{rig_name}/limits", status_code=204)
def delete_rig_limits(session: SessionDep, p: AdminDep, rig_name: RigName):
    crud.delete_limits(session, rig_name, p.actor, p.user_id)
    return Response(status_code=204)


@router.put("/{rig_name}/settings", response_model=RigSettingsPublic)
def set_rig_settings(session: SessionDep, p: AdminDep, rig_name: RigName, body: RigSettingsUpdate):
    """``two_person``: a hardware run on this rig is claimed only once an operator other than its
    submitter approved it (``POST /runs/{id}/approve``)."""
    row = crud.set_settings(session, rig_name, body.two_person, p.actor, p.user_id)
    return RigSettingsPublic(name=row.rig_name, two_person=row.two_person, updated_by=row.updated_by,
                             updated_at=row.updated_at)
