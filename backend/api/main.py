"""All routers, mounted by backend.main under /api/v1."""

from fastapi import APIRouter

from backend.api.routes import (
    audit,
    auth,
    designs,
    engine_api,
    engines,
    experiments,
    health,
    records,
    rigs,
    runs,
    users,
)
from backend.api.ws import live

api_router = APIRouter()
for r in (auth, users, records, experiments, runs, designs, engines, rigs, engine_api, health, audit):
    api_router.include_router(r.router)
api_router.include_router(live.router)
