"""A real ``hailfleet serve`` process on a free loopback port, for end-to-end tests and benches.

    with Server(database_url, admin_token="t") as srv:
        httpx.get(srv.url + "/healthz")

Every wait is bounded; the process is always stopped (SIGTERM, then SIGKILL) on exit.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import httpx
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import make_url

from app.engine import Network
from app.models import Batch, HailCount, LinkStat, NetworkRecord, NodeStat

__all__ = [
    "Server",
    "ServerError",
    "Totals",
    "free_port",
    "logged_batches",
    "random_batch",
    "stored_totals",
]

_HOST = "127.0.0.1"


class ServerError(RuntimeError):
    """The server did not come up (the message carries the tail of its log)."""


def free_port() -> int:
    """A TCP port on loopback that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((_HOST, 0))
        return int(s.getsockname()[1])


def _command(port: int) -> list[str]:
    script = Path(sys.executable).with_name("hailfleet")
    base = [str(script)] if script.exists() else [sys.executable, "-m", "app.cli"]
    return [*base, "serve", "--host", _HOST, "--port", str(port)]


class Server:
    """``hailfleet serve`` on `database_url` with `admin_token`; ``start()`` waits for /healthz.

    ``kill()`` sends SIGKILL (no shutdown at all), ``stop()`` a graceful SIGTERM; ``start()``
    may be called again afterwards, on a new port, against the same database.
    """

    def __init__(
        self,
        database_url: str,
        admin_token: str,
        *,
        env: dict[str, str] | None = None,
        startup_timeout: float = 30.0,
        log_dir: str | os.PathLike[str] | None = None,
    ) -> None:
        self.database_url = database_url
        self.admin_token = admin_token
        self.extra_env = dict(env or {})
        self.startup_timeout = startup_timeout
        self.log_dir = Path(log_dir) if log_dir is not None else Path(tempfile.mkdtemp())
        self.process: subprocess.Popen[bytes] | None = None
        self.port = 0
        self.starts = 0
        self._log: IO[bytes] | None = None
        self._log_path: Path | None = None

    @property
    def url(self) -> str:
        return f"http://{_HOST}:{self.port}"

    @property
    def admin(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.admin_token}"}

    def log_tail(self, n: int = 4000) -> str:
        if self._log_path is None or not self._log_path.exists():
            return ""
        return self._log_path.read_bytes()[-n:].decode(errors="replace")

    def start(self) -> Server:
        """Start the process (retrying on another port if one was taken) and wait for it."""
        if self.process is not None and self.process.poll() is None:
            raise ServerError("the server is already running")
        error: ServerError | None = None
        for _attempt in range(3):
            try:
                self._start_once()
                return self
            except ServerError as exc:
                error = exc
                self._reap()
        assert error is not None
        raise error

    def _start_once(self) -> None:
        self.starts += 1
        self.port = free_port()
        env = {
            **os.environ,
            "HAILFLEET_DATABASE_URL": self.database_url,
            "HAILFLEET_ADMIN_TOKEN": self.admin_token,
            "HAILFLEET_LOG_LEVEL": "WARNING",
            "PYTHONUNBUFFERED": "1",
            **self.extra_env,
        }
        self._log_path = self.log_dir / f"server-{self.starts}.log"
        self._log = self._log_path.open("wb")
        self.process = subprocess.Popen(
            _command(self.port),
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=Path(__file__).resolve().parents[2],
        )
        deadline = time.monotonic() + self.startup_timeout
        with httpx.Client(timeout=2.0, trust_env=False) as client:
            while time.monotonic() < deadline:
                if self.process.poll() is not None:
                    raise ServerError(
                        f"hailfleet serve exited with {self.process.returncode}:\n"
                        + self.log_tail()
                    )
                try:
                    if client.get(self.url + "/healthz").status_code == 200:
                        return
                except httpx.TransportError:
                    pass
                time.sleep(0.05)
        raise ServerError(
            f"hailfleet serve did not answer /healthz in {self.startup_timeout} s:\n"
            + self.log_tail()
        )

    def kill(self) -> None:
        """SIGKILL: the process gets no chance to finish anything."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
        self._reap()

    def stop(self, timeout: float = 10.0) -> None:
        """SIGTERM and wait; SIGKILL if it does not exit within `timeout`."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.send_signal(signal.SIGKILL)
        self._reap()

    def _reap(self) -> None:
        if self.process is not None:
            try:
                self.process.wait(10.0)
            except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL cannot be ignored
                self.process.kill()
                self.process.wait(10.0)
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self.stop()


# -- workload: random batches and the statistics they imply ----------------------------------


@dataclass
class Totals:
    """Sufficient statistics keyed by link / node id, computed independently of the service."""

    pedestrians: Counter[str] = field(default_factory=Counter)
    window_us: Counter[str] = field(default_factory=Counter)
    customers: Counter[str] = field(default_factory=Counter)
    non_customers: Counter[str] = field(default_factory=Counter)
    hails: Counter[tuple[str, int]] = field(default_factory=Counter)
    node_window_us: Counter[str] = field(default_factory=Counter)

    def add(self, batch: dict[str, Any], horizon_s: float = 300.0) -> None:
        """Add what one accepted batch body contributes."""
        for lc in batch.get("link_counts", []):
            self.pedestrians[lc["link"]] += lc["pedestrians"]
            self.window_us[lc["link"]] += max(1, round(lc["window_s"] * 1e6))
        for no in batch.get("node_observations", []):
            self.non_customers[no["node"]] += no["non_customers"]
            self.node_window_us[no["node"]] += max(1, round(no["window_s"] * 1e6))
        for pu in batch.get("pickups", []):
            self.customers[pu["node"]] += 1
            self.hails[(pu["node"], math.floor(pu["time"] / horizon_s))] += 1

    def clean(self) -> Totals:
        """The same totals without zero entries (so that ``==`` compares what matters)."""
        return Totals(*(Counter({k: v for k, v in c.items() if v}) for c in self._counters()))

    def _counters(self) -> tuple[Counter[Any], ...]:
        return (
            self.pedestrians,
            self.window_us,
            self.customers,
            self.non_customers,
            self.hails,
            self.node_window_us,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Totals):
            return NotImplemented
        return self.clean()._counters() == other.clean()._counters()

    __hash__ = None  # type: ignore[assignment]


def random_batch(
    rng: random.Random,
    seq: int,
    event_time: float,
    links: list[str],
    nodes: list[str],
    *,
    max_items: int = 6,
) -> dict[str, Any]:
    """A valid batch of up to `max_items` of each kind, all at or before `event_time`."""

    def when() -> float:
        return round(max(0.0, event_time - rng.uniform(0.0, 20.0)), 3)

    body: dict[str, Any] = {
        "seq": seq,
        "event_time": event_time,
        "link_counts": [
            {
                "link": rng.choice(links),
                "pedestrians": rng.randint(0, 9),
                "window_s": rng.randint(1, 400) / 8.0,
                "time": when(),
            }
            for _ in range(rng.randint(0, max_items))
        ],
        "node_observations": [
            {
                "node": rng.choice(nodes),
                "non_customers": rng.randint(0, 5),
                "window_s": 30.0,
                "time": when(),
            }
            for _ in range(rng.randint(0, max_items))
        ],
        "pickups": [{"node": rng.choice(nodes), "time": when()} for _ in range(rng.randint(0, 2))],
    }
    if rng.random() < 0.5:
        body["status"] = {"node": rng.choice(nodes), "state": "free", "time": event_time}
    return body


def _current_network(conn: Any) -> tuple[int, Network]:
    nid, data = conn.execute(
        select(NetworkRecord.id, NetworkRecord.data).where(NetworkRecord.current)
    ).one()
    return nid, Network.from_dict(json.loads(data))


def stored_totals(database_url: str) -> Totals:
    """The statistics stored for the current network, read from the database directly."""
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            nid, net = _current_network(conn)
            out = Totals()
            for i, ped, win in conn.execute(
                select(LinkStat.link_index, LinkStat.pedestrians, LinkStat.window_us).where(
                    LinkStat.network_id == nid
                )
            ):
                out.pedestrians[net.link_ids[i]] = ped
                out.window_us[net.link_ids[i]] = win
            for i, cus, non, watched in conn.execute(
                select(
                    NodeStat.node_index,
                    NodeStat.customers,
                    NodeStat.non_customers,
                    NodeStat.window_us,
                ).where(NodeStat.network_id == nid)
            ):
                out.customers[net.node_ids[i]] = cus
                out.non_customers[net.node_ids[i]] = non
                out.node_window_us[net.node_ids[i]] = watched
            for i, horizon, served in conn.execute(
                select(HailCount.node_index, HailCount.horizon, HailCount.served).where(
                    HailCount.network_id == nid
                )
            ):
                out.hails[(net.node_ids[i], horizon)] = served
            return out
    finally:
        engine.dispose()


def logged_batches(database_url: str) -> dict[tuple[str, int], tuple[int, dict[str, Any]]]:
    """The event log: ``(vehicle, seq) -> (how many rows, body)``."""
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            counts = {
                (v, q): n
                for v, q, n in conn.execute(
                    select(Batch.vehicle_id, Batch.seq, func.count()).group_by(
                        Batch.vehicle_id, Batch.seq
                    )
                )
            }
            bodies = {
                (v, q): json.loads(body)
                for v, q, body in conn.execute(select(Batch.vehicle_id, Batch.seq, Batch.body))
            }
            return {key: (counts[key], bodies[key]) for key in bodies}
    finally:
        engine.dispose()


def admin_exec(url: str, sql: str) -> None:
    """Run `sql` outside a transaction on `url`'s server (CREATE and DROP DATABASE)."""
    engine = create_engine(url, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as conn:
            conn.execute(text(sql))
    finally:
        engine.dispose()


def scratch_postgres(base: str, prefix: str, *, template: str | None = None) -> Iterator[str]:
    """Yield the URL of a new database on `base`'s server named ``<prefix>_<random>`` (a copy
    of `template` if given, else empty), dropped afterwards."""
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    copy = f' TEMPLATE "{template}"' if template else ""
    admin_exec(base, f'CREATE DATABASE "{name}"{copy}')
    try:
        yield make_url(base).set(database=name).render_as_string(hide_password=False)
    finally:
        admin_exec(base, f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
