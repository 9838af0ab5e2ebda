"""GET /health: answered from the watchdog's last database pass (no thread, no connection), else
by asking the database; 503 when it does not answer."""

from __future__ import annotations


def test_health_ok_then_degraded_when_the_database_is_gone(client, app):
    r = client.get("/api/v1/health")
    assert r.status_code == 200 and r.json()["database"] == "ok"
    app.state.watchdog.check()                       # a pass: /health needs no query now
    asked = []

    def broken():
        asked.append(1)
        raise ConnectionError("database unreachable")

    app.state.run_sessionmaker = broken
    assert client.get("/api/v1/health").status_code == 200 and not asked
    app.state.watchdog.last_ok = app.state.watchdog.clock() - 60   # no fresh pass: it asks
    r = client.get("/api/v1/health")
    assert asked and r.status_code == 503
    assert r.json()["status"] == "degraded" and "ConnectionError" in r.json()["database"]
