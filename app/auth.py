"""Bearer tokens, and who a token belongs to: the one place tokens are made and compared.

Tokens are random; a vehicle's is stored only as its SHA-256 digest; every comparison takes
time independent of where the two differ.  :func:`refusal` decides for every caller (REST
dependencies raise what it returns, WebSockets close with its message) from what a
:class:`TokenLookup` (any :class:`app.store.Store`) answers; it does no other I/O.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from typing import Literal, Protocol

from app.errors import DomainError, Forbidden, NotFound, Unauthorized

__all__ = ["Access", "TokenLookup", "hash_token", "new_token", "refusal", "token_matches"]

Access = Literal["admin", "read", "vehicle"]
"""What a caller asks to do: an admin operation, a read, or act as the path's vehicle."""


class TokenLookup(Protocol):
    """The two reads authentication needs (:class:`app.store.Store` has them)."""

    def token_hash(self, vehicle_id: str) -> str | None: ...
    def token_owner(self, token_hash: str) -> str | None: ...


def new_token() -> str:
    """A fresh random bearer token."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """The digest stored in place of a token."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_matches(token: str, digest: str) -> bool:
    """Whether `token` hashes to `digest`, in time independent of where they differ."""
    return hmac.compare_digest(hash_token(token), digest)


def _is_admin(token: str, admin_token: str) -> bool:
    return hmac.compare_digest(token.encode(), admin_token.encode())


def refusal(
    token: str | None,
    access: Access,
    *,
    admin_token: str,
    lookup: TokenLookup | None = None,
    vehicle_id: str | None = None,
    open_reads: bool = False,
) -> DomainError | None:
    """Why `token` may not have `access` (``None``: it may).

    Parameters
    ----------
    token
        The caller's bearer token, if any.
    access
        ``"admin"``: only the admin token.  ``"read"``: anyone with `open_reads`, else the
        admin's or any vehicle's token.  ``"vehicle"``: only the token of `vehicle_id`.
    admin_token
        The service's admin token.
    lookup
        Where vehicles' token digests are read; only what the decision needs is read (one
        indexed read when a vehicle presents its own token).  Not needed for ``"admin"``, nor
        for ``"read"`` with `open_reads`.
    vehicle_id
        The path's vehicle, for ``"vehicle"``.
    open_reads
        Whether reads need no token.

    Returns
    -------
    DomainError or None
        :class:`~app.errors.Unauthorized` for no token or an unknown one;
        :class:`~app.errors.Forbidden` for another vehicle's token;
        :class:`~app.errors.NotFound` for the admin token on a vehicle that does not exist.

    Examples
    --------
    >>> class Nobody:
    ...     def token_hash(self, vehicle_id): return None
    ...     def token_owner(self, token_hash): return None
    >>> refusal("s3cret", "admin", admin_token="s3cret") is None
    True
    >>> refusal("guess", "admin", admin_token="s3cret").message
    'wrong admin token'
    >>> refusal("s3cret", "vehicle", admin_token="s3cret", lookup=Nobody(), vehicle_id="v1")
    NotFound("no vehicle 'v1'")
    """
    if access == "admin":
        if token is None:
            return Unauthorized("an admin bearer token is required")
        return None if _is_admin(token, admin_token) else Unauthorized("wrong admin token")
    if access == "read" and open_reads:
        return None
    if lookup is None:
        raise ValueError(f"lookup is required for access {access!r}")
    if access == "read":
        if token is None:
            return Unauthorized("a bearer token is required to read")
        if _is_admin(token, admin_token) or lookup.token_owner(hash_token(token)) is not None:
            return None
        return Unauthorized("wrong token")
    if vehicle_id is None:
        raise ValueError("vehicle_id is required for access 'vehicle'")
    if token is None:
        return Unauthorized("the vehicle's bearer token is required")
    stored = lookup.token_hash(vehicle_id)
    if stored is not None and token_matches(token, stored):
        return None
    if lookup.token_owner(hash_token(token)) is not None:
        return Forbidden(f"this token belongs to another vehicle, not {vehicle_id!r}")
    if stored is None and _is_admin(token, admin_token):
        return NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
    return Unauthorized("wrong vehicle token")
