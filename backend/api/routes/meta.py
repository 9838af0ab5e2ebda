"""Facts of the core the browser needs (controllers, limit keys with units, channels, spec bounds),
served from the core itself so that no page keeps a copy."""

from __future__ import annotations

from fastapi import APIRouter

from backend.api.deps import CurrentUser
from backend.schemas.meta import MetaPublic

router = APIRouter(tags=["meta"])


def meta() -> dict:
    from rt_engine.core.channels import CHANNELS
    from rt_engine.core.control.laws import CONTROLLER_LABELS, CONTROLLERS
    from rt_engine.core.params import SimulationParams
    from rt_engine.core.runspec import MODES, QFT_CONTROLLERS, RunSpec
    from rt_engine.core.safety import LIMIT_KEYS, PEAK_KEYS

    props = RunSpec.json_schema()["properties"]

    def bounds(name):
        p = props[name]
        return {"default": p["default"], "exclusive_min": p["exclusiveMinimum"], "max": p["maximum"]}

    return {
        "controllers": [{"name": c, "label": CONTROLLER_LABELS[c], "qft": c in QFT_CONTROLLERS,
                         "damper": c != "uncontrolled"}
                        for c in CONTROLLERS],
        "modes": list(MODES),
        "limit_keys": [{"key": k.key, "unit": k.unit, "label": k.label, "lower": k.lower, "peak": k.peak,
                        "shown_factor": k.shown_as[0], "shown_unit": k.shown_as[1]} for k in LIMIT_KEYS],
        "peak_keys": list(PEAK_KEYS),
        "channels": [{"name": c.name, "unit": c.unit, "description": c.description} for c in CHANNELS],
        "scale": bounds("scale"), "dt": bounds("dt"), "duration": bounds("duration"),
        "dt_rk4_limit": SimulationParams().dt_limit(),
        "defaults": RunSpec().to_dict(),
    }


@router.get("/meta", response_model=MetaPublic)
def read_meta(p: CurrentUser):
    """The core's controllers, modes, limit keys (unit, label, bound kind), envelope peak keys,
    channels (in the sample row's order), the run spec's numeric bounds and defaults."""
    return meta()
