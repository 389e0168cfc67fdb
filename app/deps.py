"""Request dependencies: the runtime, one transaction per request, and authentication.

Each transaction has one owner.  :data:`StoreDep` is the request's write transaction (committed
when the path operation returns, else rolled back), :data:`ReadStoreDep` its read-only one;
services are handed the store and never commit.  Authentication (:data:`AdminDep`,
:data:`ReaderDep`, :data:`VehicleIdDep`) asks :func:`app.auth.refusal` and reads, when it must,
in a short read transaction of its own, before the operation's.  :data:`CurrentDep` brings the
plan and assignments up to date: a read finds them so most of the time
(:meth:`app.dispatching.service.Dispatcher.fresh`, no turn at the write gate), else
:meth:`~app.dispatching.service.Dispatcher.try_refresh` makes them so under a turn (it opens
its own transactions), and while another worker computes the horizon's plan it waits for it
without one; declare it before the operation's store, whose transaction then begins after it
and sees what it wrote.

An operation that writes takes a turn at the runtime's
write gate with :data:`WriteGateDep` before anything of it runs in the thread pool and keeps
it until its transaction has ended; :data:`StoreDep` takes one itself.  Declare it before any
dependency that reads the database, so that no connection is held while waiting.
:func:`as_vehicle` does it for a vehicle's write in one call (turn, token check, work and
commit), through the runtime's group commit, which shares the hop and the transaction between
the vehicles' writes that arrive together.  Planning and assigning take turns of their own,
only when there is something to write (:func:`up_to_date`).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Annotated, TypeVar

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.concurrency import run_in_threadpool

from app.auth import Access
from app.dispatching.schemas import AssignmentPublic
from app.dispatching.service import Current, Dispatcher
from app.runtime import Runtime
from app.store import AssignmentView, IngestView, Store

__all__ = [
    "AdminDep",
    "CredentialsDep",
    "CurrentDep",
    "PlanDep",
    "ReadStoreDep",
    "ReaderDep",
    "RuntimeDep",
    "StoreDep",
    "VehicleIdDep",
    "WriteGateDep",
    "as_vehicle",
    "reassign_soon",
    "runtime_of",
    "up_to_date",
    "vehicle_assignment",
]

log = logging.getLogger("hailfleet")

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


def get_store(runtime: RuntimeDep, _turn: WriteGateDep) -> Iterator[Store]:
    """The request's one write transaction: committed when the operation returns, else
    rolled back.

    Its scope is the path operation function, so the commit happens before the response is
    sent: an acknowledged write is a committed write.  It holds a turn at the write gate.
    """
    with runtime.stores.write() as store:
        yield store


StoreDep = Annotated[Store, Depends(get_store, scope="function")]


def get_read_store(runtime: RuntimeDep) -> Iterator[Store]:
    """The request's read-only transaction (never committed)."""
    with runtime.stores.read() as store:
        yield store


ReadStoreDep = Annotated[Store, Depends(get_read_store, scope="function")]
CredentialsDep = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def _token(credentials: HTTPAuthorizationCredentials | None) -> str | None:
    return None if credentials is None else credentials.credentials


def _check(runtime: Runtime, token: str | None, access: Access, vehicle_id: str | None) -> None:
    error = runtime.refusal(token, access, vehicle_id)
    if error is not None:
        raise error


def require_admin(runtime: RuntimeDep, credentials: CredentialsDep) -> None:
    """The admin token, checked before any turn or transaction (a wrong one is looked up, in
    a read of its own, to tell a vehicle's token, 403, from an unknown one, 401)."""
    _check(runtime, _token(credentials), "admin", None)


AdminDep = Annotated[None, Depends(require_admin)]


def require_vehicle(vehicle_id: str, runtime: RuntimeDep, credentials: CredentialsDep) -> str:
    """The path's vehicle id, once its own token was presented."""
    _check(runtime, _token(credentials), "vehicle", vehicle_id)
    return vehicle_id


VehicleIdDep = Annotated[str, Depends(require_vehicle)]


def require_reader(runtime: RuntimeDep, credentials: CredentialsDep) -> None:
    """Any known token (admin, viewer or vehicle), or none when ``open_reads`` is on."""
    _check(runtime, _token(credentials), "read", None)


ReaderDep = Annotated[None, Depends(require_reader)]


async def up_to_date(
    runtime: Runtime,
    *,
    assign: bool,
    held: bool = False,
    bounded: bool = True,
    since: int | None = None,
) -> Current:
    """What :meth:`Dispatcher.fresh` finds without a turn at the write gate, else what
    :meth:`Dispatcher.try_refresh` makes under one (held only while it runs: it commits its
    own transactions, and what the caller reads afterwards is read-only).

    While another worker (a request, a replica) computes the horizon's plan, ``try_refresh``
    returns None and the plan is waited for (:meth:`Dispatcher.wait_for_plan`) *without* a
    turn: waiting writes nothing (it blocks on the plan's or the assigners' lock, on
    PostgreSQL holding a reader connection), and on SQLite, whose gate has one slot, every
    batch of the process would otherwise queue behind this read for as long as the plan
    takes (or, before a dead claimer is found gone, longer).  The turn is taken again,
    queueing like any request, to write the assignments or compute the plan.  A caller that
    `held` a turn already keeps it throughout, and waits under it; `bounded` as for
    :meth:`app.write_gate.WriteGate.turn` (streams wait without a bound).

    The assignments must reflect the fleet revision `since` (:meth:`Dispatcher.try_refresh`;
    default: the revision as :meth:`Dispatcher.fresh` finds it).
    """
    dispatcher = Dispatcher(runtime)

    found = await run_in_threadpool(dispatcher.fresh_or_revision, assign=assign, since=since)
    if isinstance(found, Current):
        return found
    if assign and since is None:
        since = found
    if held:
        return await run_in_threadpool(dispatcher.refresh, assign=assign, since=since)
    while True:
        async with runtime.write_gate.turn(bounded=bounded):
            made = await run_in_threadpool(dispatcher.try_refresh, assign=assign, since=since)
        if made is not None:
            return made
        await run_in_threadpool(dispatcher.wait_for_plan)


def reassign_soon(runtime: Runtime) -> None:
    """Have the fleet reassigned in the background, once (a reassignment already pending in
    this process covers the request): after a committed batch that opened a waiting slot,
    which can give any free vehicle a new order though none of them changed.  A vehicle's read
    needs only the assignments made since its own change (:func:`vehicle_assignment`), so
    without this the slot would wait for a read that needs them.
    """
    if runtime.reassigning is not None and not runtime.reassigning.done():
        runtime.reassign_again = True
        return

    async def reassign() -> None:
        try:
            while True:
                runtime.reassign_again = False
                await up_to_date(runtime, assign=True, bounded=False)
                if not runtime.reassign_again:
                    return
        except Exception:
            log.exception("the reassignment after an opened slot failed")

    runtime.reassigning = asyncio.get_running_loop().create_task(reassign())


async def current(request: Request, runtime: RuntimeDep) -> Current:
    """The plan and the assignments brought up to date (they may be computed and stored)."""
    return await up_to_date(runtime, assign=True, held=bool(request.scope.get(_TURN)))


async def current_plan(request: Request, runtime: RuntimeDep) -> Current:
    """The horizon's plan, computed if nobody has (assignments as they are)."""
    return await up_to_date(runtime, assign=False, held=bool(request.scope.get(_TURN)))


CurrentDep = Annotated[Current, Depends(current)]
PlanDep = Annotated[Current, Depends(current_plan)]


class _Viewed:
    """A :class:`app.auth.TokenLookup` that answers the vehicle's digest from a view of it
    already read (an :class:`AssignmentView` or an :class:`IngestView`)."""

    def __init__(self, view: AssignmentView | IngestView, vehicle_id: str, store: Store) -> None:
        self._digest, self._vehicle_id, self._store = view.token_hash, vehicle_id, store

    def token_hash(self, vehicle_id: str) -> str | None:
        if vehicle_id == self._vehicle_id:
            return self._digest
        return self._store.token_hash(vehicle_id)

    def token_owner(self, token_hash: str) -> str | None:
        return self._store.token_owner(token_hash)


async def vehicle_assignment(
    runtime: Runtime,
    vehicle_id: str,
    credentials: HTTPAuthorizationCredentials | None,
) -> AssignmentPublic:
    """The vehicle's current order, for its own token (the errors of :func:`require_vehicle`).

    Most reads find the plan made and the assignments current: they are answered from one
    read of one snapshot (:meth:`app.store.Store.assignment_view`), token check included, in
    one hop to a worker thread.  Any other read, a refused one too, goes the long way: the
    token check on its own, :func:`up_to_date`, then the order in a read transaction.
    """
    token = _token(credentials)
    dispatcher = Dispatcher(runtime)

    def quick() -> AssignmentPublic | int | None:
        if token is None:  # refused (401) without reading the database, the long way
            return None
        if "\x00" in vehicle_id:  # no id holds one, and PostgreSQL refuses it in a parameter
            return None
        with runtime.stores.read() as store:
            view = store.assignment_view(vehicle_id)
            lookup = _Viewed(view, vehicle_id, store)
            if runtime.refusal(token, "vehicle", vehicle_id, lookup=lookup) is not None:
                return None
            found = dispatcher.assignment_if_current(store, view, vehicle_id)
            return view.changed_revision if found is None else found

    found = await run_in_threadpool(quick)
    if isinstance(found, AssignmentPublic):
        return found
    seen = found  # the vehicle's last change, which the answer must reflect
    await run_in_threadpool(_check, runtime, token, "vehicle", vehicle_id)
    current = await up_to_date(runtime, assign=True, since=seen)

    def read() -> AssignmentPublic:
        with runtime.stores.read() as store:
            return dispatcher.assignment(store, current, vehicle_id)

    return await run_in_threadpool(read)


async def as_vehicle(
    runtime: Runtime,
    vehicle_id: str,
    credentials: HTTPAuthorizationCredentials | None,
    work: Callable[[Store, str, IngestView], T],
) -> T:
    """Run ``work(store, vehicle_id, view)`` in a write transaction, as the path's vehicle.

    The job goes through the runtime's :class:`app.group_commit.GroupCommit`: on a worker
    thread, in a transaction it may share with other vehicles' writes (in a savepoint of its
    own), the token is checked on the vehicle's :meth:`app.store.Store.ingest_view` (one
    read, handed to `work`) and `work` runs; the result is returned once the transaction
    has committed.  An error undoes all of this job and nothing of the others.  The turn at
    the write gate is taken for it (:class:`app.errors.Unavailable` when none comes in time):
    the caller must not hold one already (nor a :data:`StoreDep`).

    Parameters
    ----------
    runtime
        The service's runtime.
    vehicle_id
        The vehicle of the path.
    credentials
        The request's bearer token, if any: the vehicle's own, or the error of
        :func:`app.auth.refusal` (401, 403, or 404 for an admin token and an unknown vehicle).
    work
        What to do in the transaction; it must not commit.

    Returns
    -------
    T
        What `work` returned, once committed.
    """
    token = _token(credentials)
    if token is None:  # refused without a turn at the writer or a read
        refused = runtime.refusal(None, "vehicle", vehicle_id)
        assert refused is not None
        raise refused

    def job(store: Store) -> T:
        view = store.ingest_view(vehicle_id)
        seen = _Viewed(view, vehicle_id, store)
        error = runtime.refusal(token, "vehicle", vehicle_id, lookup=seen)
        if error is not None:
            raise error
        return work(store, vehicle_id, view)

    return await runtime.group_commit.run(job)
