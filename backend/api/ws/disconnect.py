"""What every server-push WebSocket here needs: notice the client going away."""

from __future__ import annotations

import asyncio

from fastapi import WebSocket, WebSocketDisconnect

__all__ = ["until_disconnect"]


async def until_disconnect(ws: WebSocket, q: asyncio.Queue) -> None:
    """Read (and ignore) what the client sends until it goes away, then wake the forwarding loop
    with ``None`` (dropping the oldest one if the queue is full)."""
    try:
        while (await ws.receive()).get("type") != "websocket.disconnect":
            pass
    except (WebSocketDisconnect, RuntimeError):
        pass
    while True:
        try:
            q.put_nowait(None)
            return
        except asyncio.QueueFull:
            q.get_nowait()
