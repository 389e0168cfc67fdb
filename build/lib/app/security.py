"""Bearer tokens: generated at random, stored as SHA-256 digests, compared in constant time."""

from __future__ import annotations

import hashlib
import hmac
import secrets

__all__ = ["hash_token", "new_token", "token_matches"]


def new_token() -> str:
    """A fresh random bearer token."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """The digest stored in place of a token."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_matches(token: str, digest: str) -> bool:
    """Whether `token` hashes to `digest`, in time independent of where they differ."""
    return hmac.compare_digest(hash_token(token), digest)
