#!/usr/bin/env bash
# What the test suite needs from the system on a fresh Debian machine, installed only when
# missing: Chromium for the browser tests (Debian's package: Playwright downloads no browser),
# the Postgres client tools, python3-venv; and the local PostgreSQL server started if it is
# installed but stopped. Called by `make test` (and so by .ci/run); safe to run again.
set -euo pipefail
need=()
[ -x /usr/bin/chromium ] || need+=(chromium)
command -v psql >/dev/null || need+=(postgresql-client)
python3 -m venv --help >/dev/null 2>&1 || need+=(python3-venv)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then SUDO=""; elif command -v sudo >/dev/null; then SUDO="sudo"; else
    echo "system-deps: missing ${need[*]}; install them (apt-get install ${need[*]}) and run again" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  echo "system-deps: installing ${need[*]}" >&2
  $SUDO apt-get update -q
  $SUDO apt-get install -y -q "${need[@]}"
fi
# PostgreSQL: the Postgres tests need a server at 127.0.0.1:5432 (database `test`, trust auth);
# start the local cluster if it is installed and stopped (the tests skip nothing silently: see
# tests/backend/conftest.py).
if command -v pg_isready >/dev/null && ! pg_isready -h 127.0.0.1 -p 5432 >/dev/null 2>&1; then
  if ls /etc/postgresql >/dev/null 2>&1; then
    ${SUDO:-} pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql | head -n1)" main start || true
  fi
fi
