"""qftlab: remote real-time hybrid testing of QFT-controlled MR-damper buildings."""

from rt_engine import __version__

__all__ = ["__version__"]
