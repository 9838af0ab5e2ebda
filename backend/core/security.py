"""Password hashing (hashlib.scrypt) and bearer API tokens (random, stored as sha256)."""

from __future__ import annotations

import base64
import functools
import hashlib
import hmac
import secrets
import threading
import time
from collections import defaultdict, deque

__all__ = ["hash_password", "verify_password", "dummy_hash", "new_token", "hash_token", "LoginThrottle",
           "ROLE_SCOPES", "SCOPES"]

SCOPES = ("read", "operate", "admin", "engine")
# the scopes a user token of each role carries
ROLE_SCOPES = {"viewer": ("read",), "operator": ("read", "operate"), "admin": ("read", "operate", "admin")}


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode()


def hash_password(password: str, n: int = 2**14, r: int = 8, p: int = 1) -> str:
    """Hash as ``scrypt$n$r$p$salt$hash`` (base64 fields)."""
    salt = secrets.token_bytes(16)
    dk = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=32, maxmem=2**27)
    return f"scrypt${n}${r}${p}${_b64(salt)}${_b64(dk)}"


def verify_password(password: str, stored: str) -> bool:
    """Constant-time check of a password against :func:`hash_password` output."""
    try:
        algo, n, r, p, salt, dk = stored.split("$")
        if algo != "scrypt":
            return False
        got = hashlib.scrypt(password.encode(), salt=base64.b64decode(salt), n=int(n), r=int(r), p=int(p),
                             dklen=32, maxmem=2**27)
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(got, base64.b64decode(dk))


@functools.cache
def dummy_hash(n: int = 2**14) -> str:
    """A hash of a random password at cost ``n``: checked against when the user is unknown or
    inactive, so a failed login costs the same whether or not the name exists."""
    return hash_password(secrets.token_urlsafe(16), n=n)


class LoginThrottle:
    """Failed logins counted per key (``user:NAME``, ``addr:HOST``) in a sliding window.

    ``retry_after(key, limit)`` is None while the key has fewer than ``limit`` failures in the
    last ``window_s`` seconds, else the seconds until the oldest of them leaves the window.
    Thread-safe (login runs in the thread pool); ``clock`` is injectable.
    """

    def __init__(self, window_s: float, clock=time.monotonic, max_keys: int = 100_000):
        self.window_s, self.clock, self.max_keys = float(window_s), clock, max_keys
        self._fails: dict[str, deque] = defaultdict(deque)
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float) -> deque:
        q = self._fails[key]
        while q and q[0] <= now - self.window_s:
            q.popleft()
        return q

    def retry_after(self, key: str, limit: int) -> int | None:
        with self._lock:
            now = self.clock()
            q = self._recent(key, now)
            if len(q) < limit:
                if not q:
                    self._fails.pop(key, None)
                return None
            return max(1, int(q[0] + self.window_s - now + 0.999))

    def fail(self, *keys: str) -> None:
        with self._lock:
            now = self.clock()
            if len(self._fails) > self.max_keys:   # a flood of names: forget the idle ones
                for k in [k for k, q in self._fails.items() if not q or q[-1] <= now - self.window_s]:
                    del self._fails[k]
            for key in keys:
                self._recent(key, now).append(now)

    def reset(self, key: str) -> None:
        with self._lock:
            self._fails.pop(key, None)


def new_token(prefix: str = "qft") -> str:
    """A new random bearer token (shown once; only its hash is stored)."""
    return f"{prefix}_{secrets.token_urlsafe(32)}"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()
