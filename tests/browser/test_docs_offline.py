"""/docs (Swagger UI) and /redoc render in Chromium with the internet cut off: every request to a
host other than this backend is aborted; /docs attempts none (the assets are served by the
backend from the fastapi-offline package)."""

from __future__ import annotations

import threading
from urllib.parse import urlparse

import pytest
import uvicorn
from browser_helpers import SHOTS
from support.procs import free_port, wait_for

from backend.core.config import Settings
from backend.main import create_app

pytestmark = pytest.mark.browser
LOCAL = {"127.0.0.1", "localhost"}


@pytest.fixture(scope="module")
def backend(tmp_path_factory):
    home = tmp_path_factory.mktemp("docs-home")
    app = create_app(Settings(QFTLAB_HOME=home, SCRYPT_N=1024, FIRST_ADMIN_PASSWORD="docs-admin-pass-1"),
                     announce=lambda m: None)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    wait_for(lambda: server.started, 60, "the backend to start")
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    t.join(timeout=10)


@pytest.fixture
def offline(browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    outside: list[str] = []

    def route(r):
        if urlparse(r.request.url).hostname in LOCAL:
            r.continue_()
        else:
            outside.append(r.request.url)
            r.abort()

    ctx.route("**/*", route)
    pg = ctx.new_page()
    pg.set_default_timeout(60_000)
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg, outside, errors
    ctx.close()


def test_swagger_ui_renders_offline(backend, offline):
    page, outside, errors = offline
    page.goto(backend + "/docs")
    page.wait_for_selector(".swagger-ui .opblock-tag-section")
    assert page.locator(".swagger-ui .opblock").count() > 30          # every operation listed
    assert page.get_by_text("/api/v1/runs/{run_id}/export", exact=True).count() == 1
    assert page.locator(".swagger-ui .info .title").inner_text().startswith("qftlab")
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "docs-offline.png"))
    assert outside == [] and errors == []


def test_redoc_renders_offline(backend, offline):
    page, outside, errors = offline
    page.goto(backend + "/redoc")
    page.get_by_text("/api/v1/webhooks/{hook_id}/test").first.wait_for()
    # rendered from local assets; only ReDoc's decorative "powered by" logo is asked of its CDN
    assert [u for u in outside if "redoc" not in u or not u.endswith("logo-mini.svg")] == []
    assert errors == []
