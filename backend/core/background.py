"""A small pool of threads for bulk work (signal exports, record parsing).

At most ``workers`` bulk jobs run at once per process; the rest waits its turn in the queue,
holding no thread of the request pool and no connection. (Not at a lower OS priority: a
low-priority thread holding the GIL stalls every other thread of the process -- measured worse.)
"""

from __future__ import annotations

import asyncio
import threading
from concurrent.futures import ThreadPoolExecutor

__all__ = ["BulkPool"]


class BulkPool:
    """``await pool.run(fn, *args)``: ``fn`` in one of ``workers`` threads."""

    def __init__(self, workers: int = 2):
        self.workers = workers
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()

    def _pool(self) -> ThreadPoolExecutor:
        with self._lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(self.workers, thread_name_prefix="bulk")
            return self._executor

    async def run(self, fn, *args):
        return await asyncio.get_running_loop().run_in_executor(self._pool(), fn, *args)

    def shutdown(self) -> None:
        with self._lock:
            if self._executor is not None:
                self._executor.shutdown(wait=False, cancel_futures=True)
                self._executor = None
