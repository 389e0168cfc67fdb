"""What the running service shares between requests, built once at start-up."""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass, field

from sqlalchemy import Engine, select
from sqlalchemy.orm import Session, sessionmaker

from app.engine import Network
from app.models import NetworkRecord
from app.observability import Metrics
from app.settings import Settings
from app.store.sql import SqlStores

__all__ = ["NetworkCache", "Runtime"]


class NetworkCache:
    """Engine networks by record id: building one (all-pairs travel times) is not free."""

    def __init__(self, route_links: int) -> None:
        self._route_links = route_links
        self._built: dict[int, Network] = {}
        self._records: dict[int, NetworkRecord] = {}
        self._lock = threading.Lock()

    def get(self, record: NetworkRecord) -> Network:
        """The engine network of `record`, built on first use."""
        with self._lock:
            net = self._built.get(record.id)
            if net is None:
                net = Network.from_dict(json.loads(record.data), route_links=self._route_links)
                self._built[record.id] = net
            return net

    def current(self, session: Session) -> tuple[NetworkRecord, Network]:
        """The current network record and its engine network.

        Only the current record's id is read on every call; the record itself (with its JSON)
        is loaded once per id and kept, detached: records never change once written.
        """
        record_id = session.scalars(select(NetworkRecord.id).where(NetworkRecord.current)).one()
        with self._lock:
            record = self._records.get(record_id)
        if record is None:
            record = session.get_one(NetworkRecord, record_id)
            session.expunge(record)
            with self._lock:
                self._records[record_id] = record
        return record, self.get(record)


@dataclass
class Runtime:
    """Settings, database and caches of one service process.

    ``session_factory`` opens write transactions, ``read_factory`` read-only ones (on SQLite
    they differ in how a transaction begins; see :func:`app.db.create_db_engine`).
    """

    settings: Settings
    engine: Engine
    session_factory: sessionmaker[Session]
    read_factory: sessionmaker[Session]
    metrics: Metrics = field(default_factory=Metrics)
    networks: NetworkCache = field(init=False)
    stores: SqlStores = field(init=False)

    def __post_init__(self) -> None:
        self.networks = NetworkCache(self.settings.route_links)
        self.stores = SqlStores(self.session_factory, self.read_factory, self.networks)
