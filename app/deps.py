"""Request dependencies: the runtime, one transaction per request, and authentication.

An operation that may write (or plan and assign, which writes) takes a turn at the runtime's
write gate with :data:`WriteGateDep` before anything of it runs in the thread pool and keeps
it until its transaction has ended; :data:`SessionDep` takes one itself.  Declare it before
any dependency that reads the database, so that no connection is held while waiting.
:func:`as_vehicle` does it for a vehicle's write in one call (turn, token check, work and
commit), through the runtime's group commit, which shares the hop and the transaction between
the vehicles' writes that arrive together.
"""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Annotated, TypeVar

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.errors import Forbidden, NotFound, Unauthorized
from app.models import Vehicle
from app.runtime import Runtime
from app.security import hash_token, token_matches
from app.store.sql import SqlStore

__all__ = [
    "AdminDep",
    "CredentialsDep",
    "ReadSessionDep",
    "ReaderDep",
    "RuntimeDep",
    "SessionDep",
    "VehicleDep",
    "VehicleReadDep",
    "WriteGateDep",
    "as_vehicle",
    "runtime_of",
]

T = TypeVar("T")

_bearer = HTTPBearer(auto_error=False)


def runtime_of(request: Request) -> Runtime:
    """The service's runtime, for operations that take the request rather than a dependency."""
    runtime: Runtime = request.app.state.runtime
    return runtime


async def get_runtime(request: Request) -> Runtime:
    """The service's runtime (on the event loop: it does no I/O)."""
    return runtime_of(request)


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]

_TURN = "hailfleet.write_turn"


async def write_turn(request: Request, runtime: RuntimeDep) -> AsyncIterator[None]:
    """Hold a turn at the write gate until the path operation (and its transaction) is done.

    Waits on the event loop; :class:`app.errors.Unavailable` (503) after the gate's timeout.
    Taken at most once per request however many dependencies ask for it (a second turn could
    wait for the first forever), and given back after the transaction of :func:`get_session`
    ended, whose dependency it is.
    """
    if request.scope.get(_TURN):
        yield
        return
    async with runtime.write_gate.turn():
        request.scope[_TURN] = True
        try:
            yield
        finally:
            request.scope[_TURN] = False


WriteGateDep = Annotated[None, Depends(write_turn, scope="function")]


def get_session(runtime: RuntimeDep, _turn: WriteGateDep) -> Iterator[Session]:
    """The request's one transaction: committed when the operation returns, else rolled back.

    Its scope is the path operation function, so the commit happens before the response is
    sent: an acknowledged write is a committed write.  It holds a turn at the write gate.
    """
    with runtime.session_factory() as session:
        try:
            yield session
            session.commit()
        except BaseException:
            session.rollback()
            raise


SessionDep = Annotated[Session, Depends(get_session, scope="function")]


def get_read_session(runtime: RuntimeDep) -> Iterator[Session]:
    """A read-only transaction for reads (never committed)."""
    with runtime.read_factory() as session:
        yield session


ReadSessionDep = Annotated[Session, Depends(get_read_session, scope="function")]
CredentialsDep = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def _is_admin(runtime: Runtime, credentials: HTTPAuthorizationCredentials | None) -> bool:
    if credentials is None:
        return False
    return hmac.compare_digest(
        credentials.credentials.encode(), runtime.settings.admin_token.get_secret_value().encode()
    )


async def require_admin(runtime: RuntimeDep, credentials: CredentialsDep) -> None:
    """An admin token, checked on the event loop (no I/O), before any turn or transaction."""
    if credentials is None:
        raise Unauthorized("an admin bearer token is required")
    if not _is_admin(runtime, credentials):
        raise Unauthorized("wrong admin token")


AdminDep = Annotated[None, Depends(require_admin)]


def require_vehicle(
    vehicle_id: str, session: SessionDep, runtime: RuntimeDep, credentials: CredentialsDep
) -> Vehicle:
    """The vehicle of the path, authenticated by its own token, in the write transaction."""
    return _authenticate(vehicle_id, session, runtime, credentials)


def require_vehicle_read(
    vehicle_id: str, session: ReadSessionDep, runtime: RuntimeDep, credentials: CredentialsDep
) -> Vehicle:
    """The vehicle of the path, authenticated by its own token, for reads."""
    return _authenticate(vehicle_id, session, runtime, credentials)


def _authenticate(
    vehicle_id: str,
    session: Session,
    runtime: Runtime,
    credentials: HTTPAuthorizationCredentials | None,
) -> Vehicle:
    if credentials is None:
        raise Unauthorized("the vehicle's bearer token is required")
    # No id holds a NUL character, and PostgreSQL refuses one in a query parameter.
    vehicle = None if "\x00" in vehicle_id else session.get(Vehicle, vehicle_id)
    if vehicle is not None and token_matches(credentials.credentials, vehicle.token_hash):
        return vehicle
    owner = _token_owner(session, credentials.credentials)
    if owner is not None:
        raise Forbidden(f"this token belongs to another vehicle, not {vehicle_id!r}")
    if vehicle is None and _is_admin(runtime, credentials):
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
    raise Unauthorized("wrong vehicle token")


def _vehicle_id(
    vehicle_id: str,
    store: SqlStore,
    runtime: Runtime,
    credentials: HTTPAuthorizationCredentials | None,
) -> str:
    """The id of the path's vehicle if the token is its own (one indexed read), else the error
    of :func:`_authenticate`."""
    if credentials is not None and "\x00" not in vehicle_id:
        stored = store.token_hash(vehicle_id)
        if stored is not None and token_matches(credentials.credentials, stored):
            return vehicle_id
    return _authenticate(vehicle_id, store.session, runtime, credentials).id


async def as_vehicle(
    runtime: Runtime,
    vehicle_id: str,
    credentials: HTTPAuthorizationCredentials | None,
    work: Callable[[SqlStore, str], T],
) -> T:
    """Run ``work(store, vehicle_id)`` in a write transaction, as the path's vehicle.

    The job goes through the runtime's :class:`app.group_commit.GroupCommit`: on a worker
    thread, in a transaction it may share with other vehicles' writes (in a savepoint of its
    own), the token is checked and `work` runs; the result is returned once the transaction
    has committed.  An error undoes all of this job and nothing of the others.  The turn at
    the write gate is taken for it (:class:`app.errors.Unavailable` when none comes in time):
    the caller must not hold one already (nor a :data:`SessionDep`).

    Parameters
    ----------
    runtime
        The service's runtime.
    vehicle_id
        The vehicle of the path.
    credentials
        The request's bearer token, if any: the vehicle's own, or the error of
        :func:`require_vehicle` (401, 403, or 404 for an admin token and an unknown vehicle).
    work
        What to do in the transaction; it must not commit.

    Returns
    -------
    T
        What `work` returned, once committed.
    """

    def job(store: SqlStore) -> T:
        return work(store, _vehicle_id(vehicle_id, store, runtime, credentials))

    return await runtime.group_commit.run(job)


def _token_owner(session: Session, token: str) -> Vehicle | None:
    return session.scalars(select(Vehicle).where(Vehicle.token_hash == hash_token(token))).first()


VehicleDep = Annotated[Vehicle, Depends(require_vehicle)]
VehicleReadDep = Annotated[Vehicle, Depends(require_vehicle_read)]


def require_reader(
    runtime: RuntimeDep, session: ReadSessionDep, credentials: CredentialsDep
) -> None:
    """Reads are open unless ``open_reads`` is off; then any admin or vehicle token will do."""
    if runtime.settings.open_reads:
        return
    if credentials is None:
        raise Unauthorized("a bearer token is required to read")
    if (
        not _is_admin(runtime, credentials)
        and _token_owner(session, credentials.credentials) is None
    ):
        raise Unauthorized("wrong token")


ReaderDep = Annotated[None, Depends(require_reader)]
