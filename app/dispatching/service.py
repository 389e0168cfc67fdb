"""Plans and assignments: the paper's online approach, driven by the event-time clock.

A plan is computed once per horizon (``floor(clock / horizon_s)``) with the configured planner;
within a horizon, assignments are recomputed whenever the fleet changes (a vehicle leaves to
serve, becomes free, moves), refilling vacated slots.  Planning runs in its own short
transactions, not the request's: a plan row is first *claimed* (its unique key makes the claim
atomic), so two workers never compute the same horizon.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import CursorResult, delete, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.dispatching.schemas import (
    AssignmentPublic,
    ForecastPublic,
    LinkPosteriorPublic,
    NodePosteriorPublic,
    PlanPublic,
)
from app.engine import (
    Beliefs,
    Network,
    arrival_cdf,
    arrival_pmf,
    assign_vehicles,
    forecast,
    gamma_mean_var,
    plan_allocation,
)
from app.errors import Invalid, NotFound
from app.models import (
    Assignment,
    LinkStat,
    NetworkRecord,
    NodeStat,
    PlanRecord,
    ServiceState,
    Vehicle,
)
from app.runtime import Runtime

__all__ = ["Dispatcher", "beliefs_of"]

_WAIT_TIMEOUT_S = 60.0


@dataclass
class _Stats:
    pedestrians: np.ndarray
    window_s: np.ndarray
    customers: np.ndarray
    non_customers: np.ndarray


def _stats(session: Session, network_id: int, net: Network) -> _Stats:
    ped = np.zeros(net.n_links)
    win = np.zeros(net.n_links)
    for row in session.execute(
        select(LinkStat.link_index, LinkStat.pedestrians, LinkStat.window_us).where(
            LinkStat.network_id == network_id
        )
    ):
        ped[row[0]], win[row[0]] = row[1], row[2] / 1e6
    cus = np.zeros(net.n_nodes)
    non = np.zeros(net.n_nodes)
    for row in session.execute(
        select(NodeStat.node_index, NodeStat.customers, NodeStat.non_customers).where(
            NodeStat.network_id == network_id
        )
    ):
        cus[row[0]], non[row[0]] = row[1], row[2]
    return _Stats(ped, win, cus, non)


def beliefs_of(runtime: Runtime, stats: _Stats) -> Beliefs:
    """Posteriors: the configured prior plus the sufficient statistics."""
    s = runtime.settings
    return Beliefs(
        link_alpha=s.prior_link_alpha + stats.pedestrians,
        link_beta=s.prior_link_beta + stats.window_s,
        node_a=s.prior_fraction_a + stats.customers,
        node_b=s.prior_fraction_b + stats.non_customers,
    )


class Dispatcher:
    """Plans, assignments and the posterior reads of one service process."""

    def __init__(self, runtime: Runtime) -> None:
        self.runtime = runtime
        self.horizon_s = runtime.settings.horizon_s

    # -- horizons and plans --------------------------------------------------------------

    def _clock(self, session: Session) -> ServiceState:
        state = session.get(ServiceState, 1)
        assert state is not None
        return state

    def current_horizon(self, session: Session) -> int:
        return math.floor(self._clock(session).clock / self.horizon_s)

    def ensure_plan(self) -> tuple[PlanRecord, NetworkRecord, Network, int]:
        """The current horizon's plan, computing it if nobody has."""
        deadline = time.monotonic() + _WAIT_TIMEOUT_S
        while True:
            with self.runtime.read_factory() as session:
                record, net = self.runtime.networks.current(session)
                horizon = self.current_horizon(session)
                plan = session.scalars(
                    select(PlanRecord).where(
                        PlanRecord.network_id == record.id, PlanRecord.horizon == horizon
                    )
                ).first()
                if plan is not None and plan.status == "done":
                    grown = self._free_vehicles(session) > plan.n_vehicles
                    if not grown:
                        return plan, record, net, horizon
            if plan is not None and plan.status == "done":
                # Vehicles became available after the plan was made (e.g. the first ones to
                # report): plan the horizon again for the larger fleet, once.
                if self._reclaim(plan.id, plan.n_vehicles):
                    self._compute_claimed(record, net, horizon)
                continue
            if plan is None:
                if self._claim(record.id, horizon):
                    self._compute_claimed(record, net, horizon)
                    continue
            elif time.monotonic() > deadline:
                # The claimer died mid-computation: take over.
                self._compute(record, net, horizon)
                continue
            time.sleep(0.01)

    def _compute_claimed(self, record: NetworkRecord, net: Network, horizon: int) -> None:
        """Compute a plan this worker has claimed; give the claim up if that fails."""
        try:
            self._compute(record, net, horizon)
        except BaseException:
            self._release(record.id, horizon)
            raise

    def _claim(self, network_id: int, horizon: int) -> bool:
        s = self.runtime.settings
        try:
            with self.runtime.session_factory.begin() as session:
                session.add(
                    PlanRecord(
                        network_id=network_id,
                        horizon=horizon,
                        status="computing",
                        planner=s.planner,
                        eta=s.eta if s.planner == "chance_constrained" else None,
                    )
                )
        except IntegrityError:
            return False
        return True

    def _free_vehicles(self, session: Session) -> int:
        return len(
            session.scalars(
                select(Vehicle.id).where(Vehicle.node_index.is_not(None), Vehicle.state == "free")
            ).all()
        )

    def _reclaim(self, plan_id: int, n_vehicles: int) -> bool:
        """Claim a finished plan for recomputation, unless another worker already has."""
        with self.runtime.session_factory.begin() as session:
            result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
                update(PlanRecord)
                .where(
                    PlanRecord.id == plan_id,
                    PlanRecord.status == "done",
                    PlanRecord.n_vehicles == n_vehicles,
                )
                .values(status="computing")
            )
            return bool(result.rowcount)

    def _release(self, network_id: int, horizon: int) -> None:
        """Give up a claim whose computation failed, so that another attempt can be made."""
        with self.runtime.session_factory.begin() as session:
            session.execute(
                delete(PlanRecord).where(
                    PlanRecord.network_id == network_id,
                    PlanRecord.horizon == horizon,
                    PlanRecord.status == "computing",
                )
            )

    def _fleet(self, session: Session) -> tuple[list[Vehicle], dict[str, Assignment]]:
        vehicles = list(session.scalars(select(Vehicle).order_by(Vehicle.id)))
        orders = {a.vehicle_id: a for a in session.scalars(select(Assignment))}
        return vehicles, orders

    def _compute(self, record: NetworkRecord, net: Network, horizon: int) -> None:
        start = time.perf_counter()
        s = self.runtime.settings
        with self.runtime.session_factory.begin() as session:
            beliefs = beliefs_of(self.runtime, _stats(session, record.id, net))
            vehicles, _orders = self._fleet(session)
            placed = [v for v in vehicles if v.node_index is not None]
            n_free = sum(v.state == "free" for v in placed)
            fc = forecast(net, beliefs, horizon=self.horizon_s, min_count=n_free)
            plan = plan_allocation(fc, planner=s.planner, n_vehicles=n_free, eta=s.eta)
            elapsed = (time.perf_counter() - start) * 1e3
            self.runtime.metrics.planning.observe(elapsed / 1e3)
            session.execute(
                update(PlanRecord)
                .where(PlanRecord.network_id == record.id, PlanRecord.horizon == horizon)
                .values(
                    status="done",
                    vehicles=json.dumps(plan.vehicles.tolist()),
                    objective=plan.objective,
                    expected=json.dumps(fc.mean.tolist()),
                    compute_ms=elapsed,
                    n_vehicles=n_free,
                )
            )
            self._assign(session, net, beliefs, plan.vehicles, horizon, fresh=True)

    # -- assignments ---------------------------------------------------------------------

    def _assign(
        self,
        session: Session,
        net: Network,
        beliefs: Beliefs,
        plan: np.ndarray,
        horizon: int,
        *,
        fresh: bool,
    ) -> None:
        vehicles, orders = self._fleet(session)
        placed = [v for v in vehicles if v.node_index is not None]
        free = np.array([v.state == "free" for v in placed], dtype=bool)
        # A plan made for more vehicles than are free now gives up slots from its last nodes.
        plan = plan.copy()
        while plan.sum() > free.sum():
            plan[np.nonzero(plan)[0][-1]] -= 1
        slots = np.array(
            [
                o.node_index if (o := orders.get(v.id)) is not None and o.kind == "wait" else -1
                for v in placed
            ],
            dtype=np.intp,
        )
        nodes = np.array([v.node_index for v in placed], dtype=np.intp)
        result = (
            assign_vehicles(net, plan, nodes, free, slots, beliefs.link_alpha, beliefs.link_beta)
            if placed
            else None
        )
        for i, v in enumerate(placed):
            assert result is not None
            kind = result.kind[i]
            old = orders.get(v.id)
            new: tuple[str, int | None, list[int]]
            if kind == "wait":
                new = ("wait", int(result.slot[i]), [])
            elif kind == "serve":
                new = ("serve", None, [])
            else:
                route = [int(x) for x in net.routes[result.route[i]]]
                if not fresh and old is not None and old.kind == "route" and old.horizon == horizon:
                    kept = json.loads(old.route)
                    if kept and int(net.link_destination[kept[-1]]) != v.node_index:
                        route = kept
                new = ("route", None, route)
            self._store(session, v.id, horizon, new, old)
        for v in vehicles:
            if v.node_index is None:
                self._store(session, v.id, horizon, ("idle", None, []), orders.get(v.id))
        session.execute(
            update(ServiceState)
            .where(ServiceState.id == 1)
            .values(
                assigned_revision=ServiceState.fleet_revision,
                assigned_horizon=horizon,
                revision=ServiceState.revision + 1,
            )
        )

    def _store(
        self,
        session: Session,
        vehicle_id: str,
        horizon: int,
        new: tuple[str, int | None, list[int]],
        old: Assignment | None,
    ) -> None:
        kind, node, route = new
        text = json.dumps(route)
        if old is None:
            session.add(
                Assignment(
                    vehicle_id=vehicle_id,
                    horizon=horizon,
                    kind=kind,
                    node_index=node,
                    route=text,
                    version=1,
                )
            )
        elif (old.horizon, old.kind, old.node_index, old.route) != (horizon, kind, node, text):
            old.horizon, old.kind, old.node_index, old.route = horizon, kind, node, text
            old.version += 1

    def refresh(self) -> tuple[NetworkRecord, Network, int]:
        """Make the stored assignments current: plan for this horizon, fleet changes applied."""
        plan, record, net, horizon = self.ensure_plan()
        with self.runtime.read_factory() as session:
            state = self._clock(session)
            stale = state.assigned_revision != state.fleet_revision or (
                state.assigned_horizon != horizon
            )
        if stale:
            with self.runtime.session_factory.begin() as session:
                state = self._clock(session)
                if state.assigned_revision != state.fleet_revision or (
                    state.assigned_horizon != horizon
                ):
                    beliefs = beliefs_of(self.runtime, _stats(session, record.id, net))
                    vehicles = np.array(json.loads(plan.vehicles), dtype=np.int64)
                    self._assign(session, net, beliefs, vehicles, horizon, fresh=False)
        return record, net, horizon

    def assignment(self, vehicle_id: str) -> AssignmentPublic:
        """The vehicle's current order."""
        _record, net, horizon = self.refresh()
        with self.runtime.read_factory() as session:
            order = session.get(Assignment, vehicle_id)
            if order is None:
                if session.get(Vehicle, vehicle_id) is None:
                    raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
                return self._public(vehicle_id, horizon, "idle", None, [], 0, net)
            return self._public(
                vehicle_id,
                order.horizon,
                order.kind,
                order.node_index,
                json.loads(order.route),
                order.version,
                net,
            )

    def _public(
        self,
        vehicle_id: str,
        horizon: int,
        kind: str,
        node: int | None,
        route: list[int],
        version: int,
        net: Network,
    ) -> AssignmentPublic:
        return AssignmentPublic(
            vehicle_id=vehicle_id,
            horizon=horizon,
            horizon_start=horizon * self.horizon_s,
            horizon_end=(horizon + 1) * self.horizon_s,
            kind=kind,
            node=None if node is None else net.node_ids[node],
            route=[net.link_ids[i] for i in route],
            version=version,
        )

    def plan(self) -> PlanPublic:
        plan, _record, net, horizon = self.ensure_plan()
        counts = json.loads(plan.vehicles)
        return PlanPublic(
            horizon=horizon,
            horizon_start=horizon * self.horizon_s,
            horizon_end=(horizon + 1) * self.horizon_s,
            planner=plan.planner,
            eta=plan.eta,
            vehicles={net.node_ids[i]: int(c) for i, c in enumerate(counts) if c},
            objective=plan.objective,
            compute_ms=plan.compute_ms,
        )

    # -- posterior reads -----------------------------------------------------------------

    def _beliefs(self, session: Session) -> tuple[Network, _Stats, Beliefs]:
        record, net = self.runtime.networks.current(session)
        stats = _stats(session, record.id, net)
        return net, stats, beliefs_of(self.runtime, stats)

    def link_posteriors(self, session: Session) -> list[LinkPosteriorPublic]:
        net, stats, bel = self._beliefs(session)
        mean, var = gamma_mean_var(bel.link_alpha, bel.link_beta)
        return [
            LinkPosteriorPublic(
                link=net.link_ids[i],
                alpha=float(bel.link_alpha[i]),
                beta=float(bel.link_beta[i]),
                mean=float(mean[i]),
                variance=float(var[i]),
                pedestrians=int(stats.pedestrians[i]),
                observed_s=float(stats.window_s[i]),
            )
            for i in range(net.n_links)
        ]

    def node_posteriors(self, session: Session) -> list[NodePosteriorPublic]:
        net, stats, bel = self._beliefs(session)
        alpha, beta = bel.node_rates(net.link_origin)
        mean, var = gamma_mean_var(alpha, beta)
        a, b = bel.node_a, bel.node_b
        frac = a / (a + b)
        return [
            NodePosteriorPublic(
                node=net.node_ids[i],
                alpha=float(alpha[i]),
                beta=float(beta[i]),
                rate_mean=float(mean[i]),
                rate_variance=float(var[i]),
                a=float(a[i]),
                b=float(b[i]),
                fraction_mean=float(frac[i]),
                expected_customers=float(frac[i] * mean[i] * self.horizon_s),
                customers=int(stats.customers[i]),
                non_customers=int(stats.non_customers[i]),
            )
            for i in range(net.n_nodes)
        ]

    def forecast(self, session: Session, node_id: str, max_count: int) -> ForecastPublic:
        net, _, bel = self._beliefs(session)
        try:
            n = net.node_index(node_id)
        except ValueError:
            raise NotFound(f"no node {node_id!r}", field="node_id") from None
        if not 0 <= max_count <= 1000:
            raise Invalid("max_count must be in [0, 1000]", field="max_count")
        alpha, beta = bel.node_rates(net.link_origin)
        args = (alpha[n], beta[n], bel.node_a[n], bel.node_b[n], self.horizon_s, max_count)
        return ForecastPublic(
            node=node_id,
            horizon_s=self.horizon_s,
            pmf=arrival_pmf(*args).tolist(),
            cdf=arrival_cdf(*args).tolist(),
        )
