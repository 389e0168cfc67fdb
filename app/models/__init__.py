"""ORM models: every table of the service.

Posteriors are stored as *sufficient statistics* (pedestrians counted and observation time on
links; customers picked up and non-customers seen at nodes), all integers (time in
microseconds), so that they are exact and independent of the order in which concurrent batches
commit; the hyperparameters are the configured prior plus these sums.  The one exception is a
node's non-customers, whose observation windows are merged against the node's watermark
(``observed_until_us``) so that co-located shuttles count each pedestrian once: batches with
node windows are applied in the order of the log.  The append-only ``batches`` table is the
event log every statistic can be rebuilt from.
"""

from __future__ import annotations

from sqlalchemy import (
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    UniqueConstraint,
    true,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

__all__ = [
    "Assignment",
    "Base",
    "Batch",
    "ForgettingSum",
    "HailCount",
    "LinkStat",
    "NetworkRecord",
    "NodeStat",
    "PlanRecord",
    "ServiceState",
    "Vehicle",
]


class Base(DeclarativeBase):
    pass


class NetworkRecord(Base):
    """A loaded network; exactly one is current."""

    __tablename__ = "networks"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200))
    data: Mapped[str] = mapped_column(Text)
    n_nodes: Mapped[int] = mapped_column(Integer)
    n_links: Mapped[int] = mapped_column(Integer)
    current: Mapped[bool] = mapped_column(Boolean, default=True, index=True)


class LinkStat(Base):
    """Moving-observer counts summed per link of a network."""

    __tablename__ = "link_stats"

    network_id: Mapped[int] = mapped_column(ForeignKey("networks.id"), primary_key=True)
    link_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    pedestrians: Mapped[int] = mapped_column(BigInteger, default=0)
    window_us: Mapped[int] = mapped_column(BigInteger, default=0)
    # The latest event time (us) of a count on the link, -1 before any: the age of its evidence.
    last_us: Mapped[int] = mapped_column(BigInteger, default=-1, server_default="-1")


class NodeStat(Base):
    """Customers picked up and non-customers seen, summed per node of a network.

    ``observed_until_us`` is the node's watermark: the latest end (event time, us) of a
    node-observation window counted there, 0 before any.  A window counts only its part after
    it, so pedestrians seen by several shuttles at once count once
    (:mod:`app.observations.windows`); ``window_us`` sums those parts, the time watched.
    """

    __tablename__ = "node_stats"

    network_id: Mapped[int] = mapped_column(ForeignKey("networks.id"), primary_key=True)
    node_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    customers: Mapped[int] = mapped_column(BigInteger, default=0)
    non_customers: Mapped[int] = mapped_column(BigInteger, default=0)
    observed_until_us: Mapped[int] = mapped_column(BigInteger, default=0, server_default="0")
    window_us: Mapped[int] = mapped_column(BigInteger, default=0, server_default="0")


class ForgettingSum(Base):
    """A statistic's observations of one epoch, weighted for forgetting, in fixed point.

    Kept only while a half-life is set (``service_state.half_life_s``); the value is
    ``hi * 2 ** 32 + lo`` (see :mod:`app.observations.forgetting`).
    """

    __tablename__ = "forgetting_sums"

    network_id: Mapped[int] = mapped_column(ForeignKey("networks.id"), primary_key=True)
    stat: Mapped[str] = mapped_column(String(16), primary_key=True)
    item: Mapped[int] = mapped_column(Integer, primary_key=True)  # link or node index
    epoch: Mapped[int] = mapped_column(BigInteger, primary_key=True)
    hi: Mapped[int] = mapped_column(BigInteger, default=0)
    lo: Mapped[int] = mapped_column(BigInteger, default=0)


class HailCount(Base):
    """Hails served per node and planning horizon."""

    __tablename__ = "hail_counts"

    network_id: Mapped[int] = mapped_column(ForeignKey("networks.id"), primary_key=True)
    node_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    horizon: Mapped[int] = mapped_column(BigInteger, primary_key=True)
    served: Mapped[int] = mapped_column(BigInteger, default=0)


class Vehicle(Base):
    """A registered shuttle and its last reported state."""

    __tablename__ = "vehicles"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    token_hash: Mapped[str] = mapped_column(String(64))
    state: Mapped[str] = mapped_column(String(16), default="free")
    node_index: Mapped[int | None] = mapped_column(Integer, nullable=True)
    x: Mapped[float | None] = mapped_column(Float, nullable=True)
    y: Mapped[float | None] = mapped_column(Float, nullable=True)
    state_time: Mapped[float | None] = mapped_column(Float, nullable=True)
    # The link it drove into `node_index`, as its latest report said: tells when a route that
    # passes its last node earlier is really done.
    last_link: Mapped[int | None] = mapped_column(Integer, nullable=True)
    revision: Mapped[int] = mapped_column(BigInteger, default=0)
    # The fleet revision its last report that could change assignments made (its reads need
    # assignments made since: service_state.assigned_revision at least this).
    changed_revision: Mapped[int] = mapped_column(BigInteger, default=0)


class Batch(Base):
    """The event log: every accepted observation batch, as accepted."""

    __tablename__ = "batches"
    __table_args__ = (UniqueConstraint("vehicle_id", "seq", name="uq_batches_vehicle_seq"),)

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(ForeignKey("vehicles.id"), index=True)
    seq: Mapped[int] = mapped_column(BigInteger)
    digest: Mapped[str] = mapped_column(String(64))
    body: Mapped[str] = mapped_column(Text)
    network_id: Mapped[int] = mapped_column(ForeignKey("networks.id"))
    event_time: Mapped[float] = mapped_column(Float)
    n_observations: Mapped[int] = mapped_column(Integer)


class ServiceState(Base):
    """One row: the service's event-time clock and a revision counter for change streams.

    The clock is the second-largest of the vehicles' latest event times (a quorum of two,
    :meth:`app.store.Store.advance`); the two largest are kept here, so that a batch moves it
    without reading every vehicle: ``clock_lead`` is the largest, reported by
    ``clock_lead_vehicle`` (None before any batch), and ``clock_second`` the largest among the
    other vehicles (None until a second vehicle reported).
    """

    __tablename__ = "service_state"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    clock: Mapped[float] = mapped_column(Float, default=0.0)
    clock_lead_vehicle: Mapped[str | None] = mapped_column(String(64), nullable=True)
    clock_lead: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    clock_second: Mapped[float | None] = mapped_column(Float, nullable=True)
    started: Mapped[bool] = mapped_column(Boolean, default=False)
    revision: Mapped[int] = mapped_column(BigInteger, default=0)
    fleet_revision: Mapped[int] = mapped_column(BigInteger, default=0)
    assigned_revision: Mapped[int] = mapped_column(BigInteger, default=-1)
    assigned_horizon: Mapped[int] = mapped_column(BigInteger, default=-1)
    # The half-life the forgetting sums were accumulated with (None: none are kept).
    half_life_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    # False after migration 0007 on a database with a log: node_stats.window_us is still to be
    # summed from it (app.main sums it at start-up).
    node_window_time: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())


class PlanRecord(Base):
    """The plan of one horizon; its unique key makes sure it is computed once."""

    __tablename__ = "plans"
    __table_args__ = (UniqueConstraint("network_id", "horizon", name="uq_plans_horizon"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    network_id: Mapped[int] = mapped_column(ForeignKey("networks.id"))
    horizon: Mapped[int] = mapped_column(BigInteger)
    status: Mapped[str] = mapped_column(String(16), default="computing")
    planner: Mapped[str] = mapped_column(String(32))
    eta: Mapped[float | None] = mapped_column(Float, nullable=True)
    vehicles: Mapped[str] = mapped_column(Text, default="[]")
    objective: Mapped[float] = mapped_column(Float, default=0.0)
    expected: Mapped[str] = mapped_column(Text, default="[]")
    compute_ms: Mapped[float] = mapped_column(Float, default=0.0)
    # Vehicles with a position when the plan was made: more appearing later triggers a replan.
    n_vehicles: Mapped[int] = mapped_column(Integer, default=0)
    # Wall-clock time (epoch s) of the claim, and who made it ("host:pid"): the worker that
    # computes holds the plan's lock meanwhile (app.store.Stores.plan_lock), so a claim left
    # "computing" by a worker that died is taken over at once.  Claims without an owner were
    # made by a version that took no lock: those are taken over after a while.
    claimed_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    claimed_by: Mapped[str | None] = mapped_column(String(200), nullable=True)


class Assignment(Base):
    """The current order of each vehicle."""

    __tablename__ = "assignments"

    vehicle_id: Mapped[str] = mapped_column(ForeignKey("vehicles.id"), primary_key=True)
    horizon: Mapped[int] = mapped_column(BigInteger)
    kind: Mapped[str] = mapped_column(String(16))
    node_index: Mapped[int | None] = mapped_column(Integer, nullable=True)
    route: Mapped[str] = mapped_column(Text, default="[]")
    version: Mapped[int] = mapped_column(BigInteger, default=1)
