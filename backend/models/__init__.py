"""SQLAlchemy 2 models (tables only; the API schemas live in backend.schemas)."""

from backend.models.base import Base
from backend.models.lab import Design, Engine, Record, Rig, RigLimit, RigSetting
from backend.models.queue import QUEUE_ROW_ID, LabQueue, QueueState
from backend.models.runs import Experiment, FailCause, Run, RunIndices, RunSignalChunk, RunState
from backend.models.studies import Study, StudyCase, StudyCaseRun, StudyState
from backend.models.users import ApiToken, AuditEntry, Role, User
from backend.models.webhooks import WEBHOOK_EVENTS, Webhook

__all__ = ["Base", "User", "ApiToken", "AuditEntry", "Role", "Engine", "Rig", "RigLimit", "RigSetting",
           "LabQueue", "QueueState", "QUEUE_ROW_ID", "Record", "Design", "Experiment", "Run", "RunState",
           "FailCause", "RunSignalChunk", "RunIndices", "Study", "StudyCase", "StudyCaseRun", "StudyState",
           "Webhook", "WEBHOOK_EVENTS"]
