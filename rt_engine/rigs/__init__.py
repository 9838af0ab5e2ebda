"""Rig drivers (virtual, network), the wire protocol, and the rig emulator."""
