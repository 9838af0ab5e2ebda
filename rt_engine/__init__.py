"""rt_engine: the real-time hybrid-testing engine and its pure physics/control library.

The pure part (``model``, ``control``, ``qft``, ``hybrid``, ``simulate``, ``indices``,
``channels``, ``params``) imports only numpy/scipy/control/numba: no web, DB, clock or I/O.
The parts around it (``rigs``, ``safety``, ``engine``, the CLIs) do the I/O.
"""
