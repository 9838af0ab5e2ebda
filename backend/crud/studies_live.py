"""Live progress of studies over WebSocket: the run feeds' pub/sub (`backend.live.LiveHub`),
a second instance keyed by study id, kept on ``app.state.study_hub`` (made on first use).

Publishers are the study-runner API (results, heartbeat, finish) and the cancel route: each
publishes the study's public status; a final state publishes status then ``end``. Viewers:
``WS /api/v1/studies/{id}/live?token=...`` (``backend.api.routes.studies``).
"""

from __future__ import annotations

import threading

from fastapi.encoders import jsonable_encoder

from backend.live import LiveHub
from backend.models.studies import STUDY_FINAL_STATES

__all__ = ["study_hub", "study_status", "publish"]

_LOCK = threading.Lock()


def study_hub(app) -> LiveHub:
    hub = getattr(app.state, "study_hub", None)
    if hub is None:
        with _LOCK:
            hub = getattr(app.state, "study_hub", None)
            if hub is None:
                hub = app.state.study_hub = LiveHub()
    return hub


def study_status(s) -> dict:
    """A study's ``status`` payload: its public view without the spec, JSON-ready."""
    from backend.crud.studies import study_public

    d = study_public(s)
    d.pop("spec", None)
    d["study_id"] = d.pop("id")
    return jsonable_encoder(d)


def publish(app, s) -> None:
    """Tell a study's viewers its status (and ``end`` once it is final)."""
    hub = study_hub(app)
    if hub.n_viewers(s.id) == 0:
        return
    status = study_status(s)
    if s.state in STUDY_FINAL_STATES:
        hub.publish_end(s.id, status)
    else:
        hub.publish_status(s.id, status)
