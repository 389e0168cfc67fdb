"""Bearer tokens, and who a token belongs to: the one place tokens are made and compared.

Four kinds of caller: the admin (``HAILFLEET_ADMIN_TOKEN``), the viewer (a read-only token for
dashboards, ``HAILFLEET_VIEWER_TOKEN``), a vehicle (its own token, issued at registration), and
anyone else.  Tokens are random; a vehicle's is stored only as its SHA-256 digest; every
comparison takes time independent of where the two differ.  :func:`refusal` decides for every
caller (REST dependencies raise what it returns, WebSockets close with its code and message)
from what a :class:`TokenLookup` (any :class:`app.store.Store`) answers; it does no other I/O.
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


def _same(token: str, secret: str | None) -> bool:
    return secret is not None and hmac.compare_digest(token.encode(), secret.encode())


_VIEWER_ONLY_READS = "a viewer token may only read"


def refusal(
    token: str | None,
    access: Access,
    *,
    admin_token: str,
    viewer_token: str | None = None,
    lookup: TokenLookup | None = None,
    vehicle_id: str | None = None,
    open_reads: bool = False,
) -> DomainError | None:
    """Why `token` may not have `access` (``None``: it may).

    A token is the admin's, the viewer's, a vehicle's, or unknown.  No token or an unknown one
    is :class:`~app.errors.Unauthorized` (401); a known token without the right is
    :class:`~app.errors.Forbidden` (403).

    Parameters
    ----------
    token
        The caller's bearer token, if any.
    access
        ``"admin"``: only the admin token.  ``"read"``: anyone with `open_reads`, else any
        known token (admin, viewer or vehicle).  ``"vehicle"``: only the token of `vehicle_id`.
    admin_token
        The service's admin token.
    viewer_token
        The service's read-only token, if it has one.
    lookup
        Where vehicles' token digests are read; only what the decision needs is read (one
        indexed read when a vehicle presents its own token, none for the admin's or the
        viewer's on what they may do).
    vehicle_id
        The path's vehicle, for ``"vehicle"``.
    open_reads
        Whether reads need no token.

    Returns
    -------
    DomainError or None
        :class:`~app.errors.Unauthorized` for no token or an unknown one;
        :class:`~app.errors.Forbidden` for a known token that may not: another vehicle's, a
        vehicle's or the viewer's on an admin operation, the viewer's or the admin's acting as
        a vehicle; :class:`~app.errors.NotFound` for the admin token on a vehicle that does
        not exist.

    Examples
    --------
    >>> class Nobody:
    ...     def token_hash(self, vehicle_id): return None
    ...     def token_owner(self, token_hash): return None
    >>> refusal("s3cret", "admin", admin_token="s3cret") is None
    True
    >>> refusal("guess", "admin", admin_token="s3cret", lookup=Nobody()).message
    'wrong admin token'
    >>> refusal("look", "admin", admin_token="s3cret", viewer_token="look")
    Forbidden('a viewer token may only read; this operation needs the admin token')
    >>> refusal("s3cret", "vehicle", admin_token="s3cret", lookup=Nobody(), vehicle_id="v1")
    NotFound("no vehicle 'v1'")
    """
    if access == "read" and open_reads:
        return None
    if token is None:
        return Unauthorized(_REQUIRED[access])
    if access == "admin":
        if _same(token, admin_token):
            return None
        if _same(token, viewer_token):
            return Forbidden(f"{_VIEWER_ONLY_READS}; this operation needs the admin token")
        if _need(lookup, access).token_owner(hash_token(token)) is not None:
            return Forbidden("a vehicle's token may not do this; it needs the admin token")
        return Unauthorized("wrong admin token")
    if access == "read":
        if _same(token, admin_token) or _same(token, viewer_token):
            return None
        if _need(lookup, access).token_owner(hash_token(token)) is not None:
            return None
        return Unauthorized("wrong token")
    if vehicle_id is None:
        raise ValueError("vehicle_id is required for access 'vehicle'")
    store = _need(lookup, access)
    stored = store.token_hash(vehicle_id)
    if stored is not None and token_matches(token, stored):
        return None
    if _same(token, viewer_token):
        return Forbidden(f"{_VIEWER_ONLY_READS}; this operation needs the vehicle's own token")
    if _same(token, admin_token):
        if stored is None:
            return NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
        return Forbidden(f"the admin token may not act as vehicle {vehicle_id!r}; use its token")
    if store.token_owner(hash_token(token)) is not None:
        return Forbidden(f"this token belongs to another vehicle, not {vehicle_id!r}")
    return Unauthorized("wrong vehicle token")


_REQUIRED: dict[Access, str] = {
    "admin": "an admin bearer token is required",
    "read": "a bearer token is required to read",
    "vehicle": "the vehicle's bearer token is required",
}


def _need(lookup: TokenLookup | None, access: Access) -> TokenLookup:
    if lookup is None:
        raise ValueError(f"lookup is required for access {access!r}")
    return lookup
