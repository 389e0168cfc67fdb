"""What the running service shares between requests, built once at start-up."""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass, field

from app.auth import Access, TokenLookup, refusal
from app.db import POOL_TIMEOUT_S
from app.errors import DomainError
from app.group_commit import GroupCommit
from app.observability import Metrics
from app.settings import Settings
from app.store.sql import SqlStores
from app.write_gate import WriteGate

__all__ = ["Runtime"]


@dataclass
class Runtime:
    """Settings, database and shared state of one service process.

    Requests that may write take a turn at ``write_gate`` first (see
    :class:`app.write_gate.WriteGate`); observation batches and registrations go through
    ``group_commit``, which takes the turns for them.

    Group commit shares transactions only on SQLite (at most ``group_commit_max`` jobs each):
    its one writer runs them one after another anyway.  On PostgreSQL each job keeps its own
    transaction: concurrent groups would take their row locks in no common order and could
    deadlock each other.
    """

    settings: Settings
    stores: SqlStores
    metrics: Metrics = field(default_factory=Metrics)
    write_gate: WriteGate = field(init=False)
    group_commit: GroupCommit = field(init=False)
    # The background reassignment after an opened slot (app.deps.reassign_soon), and whether
    # another slot opened while it ran.
    reassigning: asyncio.Task[None] | None = field(default=None, init=False)
    reassign_again: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.write_gate = WriteGate(self.stores.writer_slots, timeout=POOL_TIMEOUT_S)
        shared = self.stores.dialect == "sqlite"
        self.group_commit = GroupCommit(
            self.write_gate,
            self.stores,
            max_group=self.settings.group_commit_max if shared else 1,
        )

    def refusal(
        self,
        token: str | None,
        access: Access,
        vehicle_id: str | None = None,
        *,
        lookup: TokenLookup | None = None,
    ) -> DomainError | None:
        """:func:`app.auth.refusal` under this process's settings.

        Vehicles' tokens are read from `lookup` (the caller's store) or, without one, (only if
        the decision needs to) in a read transaction of its own.
        """
        s = self.settings
        viewer = None if s.viewer_token is None else s.viewer_token.get_secret_value()
        with contextlib.ExitStack() as stack:
            if lookup is None:  # the store connects on its first read, if any
                lookup = stack.enter_context(self.stores.read())
            return refusal(
                token,
                access,
                admin_token=s.admin_token.get_secret_value(),
                viewer_token=viewer,
                lookup=lookup,
                vehicle_id=vehicle_id,
                open_reads=s.open_reads,
            )

    @classmethod
    def create(cls, settings: Settings) -> Runtime:
        """The runtime of `settings`: engines on its database, nothing connected yet."""
        return cls(
            settings,
            SqlStores.connect(
                settings.database_url,
                route_links=settings.route_links,
                write_slots=settings.db_write_slots,
            ),
        )
