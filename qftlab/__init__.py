"""qftlab: remote real-time hybrid testing of QFT-controlled MR-damper buildings."""

__version__ = "0.1.0"
