"""Password hashing (hashlib.scrypt) and bearer API tokens (random, stored as sha256)."""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets

__all__ = ["hash_password", "verify_password", "new_token", "hash_token", "ROLE_SCOPES", "SCOPES"]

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


def new_token(prefix: str = "qft") -> str:
    """A new random bearer token (shown once; only its hash is stored)."""
    return f"{prefix}_{secrets.token_urlsafe(32)}"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()
