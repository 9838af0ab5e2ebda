"""All routers, mounted by backend.main under /api/v1.

Each operation's documented answers include the errors it really gives (`error_responses`): the
422 body (`ValidationErrorBody`), 401/403 for every route needing a token, 404 for routes with a
path id, 409 for changing routes (state conflicts). Schemathesis checks the answers against them.
"""

from fastapi import APIRouter
from fastapi.routing import APIRoute

from backend.api.routes import (
    audit,
    auth,
    designs,
    engine_api,
    engines,
    experiments,
    exports,
    health,
    meta,
    queue,
    records,
    reports,
    rigs,
    runs,
    studies,
    study_runner_api,
    users,
    webhooks,
)
from backend.api.ws import engine_commands, live
from backend.schemas.common import ErrorBody, ValidationErrorBody

PUBLIC = {"/health", "/auth/token"}   # answered without a token
MUTATING = {"POST", "PUT", "PATCH", "DELETE"}


def error_responses(route: APIRoute) -> dict:
    """The error answers ``route`` gives, for its OpenAPI operation."""
    err = {422: {"model": ValidationErrorBody, "description": "a bad field, named in errors[].loc"}}
    if route.path not in PUBLIC:
        err[401] = {"model": ErrorBody, "description": "no, invalid, expired or revoked token"}
        err[403] = {"model": ErrorBody, "description": "the token's role, scope or kind does not allow "
                                                       "this (or the run is another engine's)"}
    if "{" in route.path or route.path.startswith("/engine/"):   # a path id, or the body's engine_id
        err[404] = {"model": ErrorBody, "description": "no such id"}
    if route.methods & MUTATING and route.path not in PUBLIC:
        err[409] = {"model": ErrorBody, "description": "not possible in the current state"}
    return err


api_router = APIRouter()
# exports and reports first: their /runs/export, /runs/report.* must not be taken for /runs/{run_id}
for r in (auth, users, records, experiments, exports, reports, runs, studies, designs, engines, rigs,
          engine_api, study_runner_api, health, audit, meta, queue, webhooks):
    for route in r.router.routes:
        if isinstance(route, APIRoute):
            route.responses = {**error_responses(route), **route.responses}
    api_router.include_router(r.router)
api_router.include_router(live.router)
api_router.include_router(engine_commands.router)
