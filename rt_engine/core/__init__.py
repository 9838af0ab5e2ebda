"""The pure physics/control core: numpy/scipy/control/numba only (``tests/test_architecture.py``)."""
