"""SQLAlchemy 2 models (tables only; the API schemas live in backend.schemas)."""

from backend.models.base import Base
from backend.models.lab import Design, Engine, Record, Rig, RigLimit
from backend.models.runs import Experiment, Run, RunIndices, RunSignalChunk, RunState
from backend.models.users import ApiToken, AuditEntry, Role, User

__all__ = ["Base", "User", "ApiToken", "AuditEntry", "Role", "Engine", "Rig", "RigLimit", "Record", "Design",
           "Experiment", "Run", "RunState", "RunSignalChunk", "RunIndices"]
