"""rt_engine: the real-time hybrid-testing engine and its pure physics/control library.

- ``rt_engine.core``: the pure physics/control core (model, control, qft, hybrid, simulate,
  indices, params, channels, safety limits and envelope checks, run spec, telemetry maths,
  prediction). numpy/scipy/control/numba only: no web, DB, clock, socket or I/O beyond reading
  the built-in records; ``tests/test_architecture.py`` enforces it transitively.
- ``rt_engine.engine``: the engine proper (executor, paced loop process, worker, backend client,
  spill/resume).
- ``rt_engine.rigs``: rig drivers (virtual, network), the wire protocol and the rig emulator.
"""

from importlib.metadata import PackageNotFoundError, version

try:   # one version, the installed package's (pyproject.toml)
    __version__ = version("qftlab")
except PackageNotFoundError:   # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
