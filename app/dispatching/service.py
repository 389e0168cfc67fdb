"""Plans and assignments: the paper's online approach, driven by the event-time clock.

A plan is computed once per horizon (``floor(clock / horizon_s)``) with the configured planner;
within a horizon, assignments are recomputed whenever the fleet changes (a vehicle leaves to
serve, becomes free, moves), refilling vacated slots.

Every method of :class:`Dispatcher` works in the store it is given, whose transaction the
caller owns, except two: :meth:`Dispatcher.refresh` (and :meth:`Dispatcher.try_refresh`)
brings the plan and the assignments up to date in short transactions of its own.  A plan row
is first *claimed* (its unique key makes the claim atomic) and the claim committed, so that
two workers never compute the same horizon; the computation and the assignments follow in
transactions of their own.  Callers refresh first, then read the answer in their own
transaction.

The worker that claims holds the plan's lock (:meth:`app.store.Stores.plan_lock`) from before
the claim until the plan is done or given up, and the lock dies with it: a plan left
"computing" whose lock is free was claimed by a worker that died, and is taken over at once.
Workers that find the lock held wait for the plan, blocked on the lock's shared kind and
writing nothing (:meth:`Dispatcher.wait_for_plan`).
"""

from __future__ import annotations

import logging
import math
import os
import socket
import time
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from typing import TypeGuard

import numpy as np
import numpy.typing as npt

from app.dispatching.schemas import (
    AssignmentPublic,
    ForecastPublic,
    LinkPosteriorPublic,
    NodePosteriorPublic,
    PlanPublic,
    PriorPublic,
)
from app.engine import (
    PAPER_PLANNERS,
    POOLED_PLANNERS,
    Beliefs,
    HailModel,
    Network,
    Planner,
    Prior,
    anchored_beliefs,
    arrival_cdf,
    arrival_pmf,
    assign_vehicles,
    exploring_prior,
    forecast,
    gamma_mean_var,
    hail_model,
    plan_allocation,
    planning_prior,
    route_ahead,
    route_done,
    watched_node_rates,
)
from app.errors import Invalid, NotFound
from app.observations.forgetting import Forgetting, forgetting_of
from app.settings import Settings
from app.store import (
    AssignmentView,
    Context,
    OrderRow,
    PlanRow,
    StateRow,
    Stats,
    Store,
    TrueCounts,
)
from app.vocabulary import ORDER_OF_ASSIGNMENT, OrderKind

__all__ = [
    "Current",
    "Dispatcher",
    "beliefs_of",
    "current_beliefs",
    "derived_prior",
    "evidence_times",
    "fit_plan",
    "forgotten",
    "hail_of",
    "node_evidence",
    "node_rate_beliefs",
    "planner_prior",
    "prior_of",
    "replan_due",
]

log = logging.getLogger("hailfleet")

# A claim without an owner (made by a version before migration 0006, which took no plan lock)
# older than this (wall-clock seconds) is taken to be a dead worker's; a plan takes well under a
# second.
_TAKEOVER_S = 10.0
# How often a claim without an owner is read again while it stands.
_POLL_S = 0.1


def _owner() -> str:
    """Who claims: this process, ``host:pid`` (asked at each claim: a forked child is another)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _standing(plan: PlanRow | None, store: Store) -> TypeGuard[PlanRow]:
    """Whether `plan` is made and stands for the fleet `store` holds (no replan due)."""
    return (
        plan is not None
        and plan.status == "done"
        and not replan_due(plan.n_vehicles, store.placed_count())
    )


def _abandoned(plan: PlanRow, now: float) -> bool:
    """Whether a "computing" `plan` may be taken over by a worker holding its lock (wall-clock
    time `now`).

    Every claimer holds the lock while its claim stands, so a claim with an owner was left by a
    worker that died.  One without was made by an earlier version, which took no lock: it is
    taken to be a dead worker's only once it is older than ``_TAKEOVER_S``.
    """
    return (
        plan.claimed_by is not None
        or plan.claimed_at is None
        or now - plan.claimed_at > _TAKEOVER_S
    )


@lru_cache(maxsize=16)
def derived_prior(
    net: Network, horizon: float, eta: float, weight: float, a: float, b: float
) -> Prior:
    """:func:`app.engine.exploring_prior` of `net`, memoised (networks are immutable and few):
    the prior the service plans with when ``HAILFLEET_PRIOR_LINK_ALPHA`` is unset."""
    return exploring_prior(
        net, horizon=horizon, eta=eta, weight_s=weight, fraction_a=a, fraction_b=b
    )


def prior_of(settings: Settings, net: Network) -> Prior:
    """The prior the service plans with on `net`: the configured one, or when
    ``prior_link_alpha`` is unset the one :func:`app.engine.exploring_prior` derives from the
    network, the horizon and eta (memoised: networks are immutable and few)."""
    s = settings
    if s.prior_link_alpha is not None:
        return Prior(s.prior_link_alpha, s.prior_link_beta, s.prior_fraction_a, s.prior_fraction_b)
    return derived_prior(
        net, s.horizon_s, s.eta, s.prior_link_beta, s.prior_fraction_a, s.prior_fraction_b
    )


@lru_cache(maxsize=16)
def hail_of(net: Network, wait_s: float) -> HailModel:
    """:func:`app.engine.hail_model` of `net`, memoised like :func:`derived_prior`."""
    return hail_model(net, wait_s=wait_s)


def current_beliefs(
    settings: Settings, planner: Planner, store: Store, network_id: int, net: Network
) -> tuple[Stats, Beliefs]:
    """The statistics and posteriors the service plans and answers with.

    Without a half-life (``HAILFLEET_HALF_LIFE_S``): the exact counts under the planner's
    prior (:func:`planner_prior`), the paper's posteriors.  With one: the counts weighted by
    age at the service's clock (:mod:`app.observations.forgetting`), on posteriors anchored
    on those long-run ones (:func:`app.engine.anchored_beliefs`), so that what ages is
    forgotten towards what was learned over the whole day, not towards the prior.
    """
    exact = store.stats(network_id, net)
    prior = planner_prior(settings, planner, net, exact)
    long_run = beliefs_of(prior, exact)
    forgetting = forgetting_of(settings.half_life_s)
    if forgetting is None:
        return exact, long_run
    clock = store.state().clock
    recent = forgotten(
        exact,
        forgetting,
        store.forgetting_sums(network_id, from_epoch=forgetting.first_read_epoch(clock)),
        at=clock,
    )
    return recent, anchored_beliefs(
        long_run,
        prior,
        pedestrians=recent.pedestrians,
        window_s=recent.window_s,
        customers=recent.customers,
        non_customers=recent.non_customers,
    )


def forgotten(
    stats: Stats, forgetting: Forgetting, sums: Iterable[tuple[str, int, int, int]], *, at: float
) -> Stats:
    """`stats` with its five sums weighted by age at clock `at`, from the stored forgetting sums.

    Parameters
    ----------
    stats
        The exact statistics (their latest event times are kept).
    forgetting
        The half-life the sums were accumulated with.
    sums
        ``(statistic, index, epoch, sum)`` rows (:mod:`app.observations.forgetting`);
        a statistic of an index without rows weighs 0.
    at
        The service's clock.
    """
    by_key: defaultdict[tuple[str, int], list[tuple[int, int]]] = defaultdict(list)
    for stat, index, epoch, value in sums:
        by_key[(stat, index)].append((epoch, value))
    out = {
        "pedestrians": np.zeros_like(stats.pedestrians),
        "window_us": np.zeros_like(stats.window_s),
        "customers": np.zeros_like(stats.customers),
        "non_customers": np.zeros_like(stats.non_customers),
        "node_window_us": np.zeros_like(stats.node_window_s),
    }
    for (stat, index), pairs in by_key.items():
        out[stat][index] = forgetting.weighted(pairs, at=at)
    return replace(
        stats,
        pedestrians=out["pedestrians"],
        window_s=out["window_us"] / 1e6,
        customers=out["customers"],
        non_customers=out["non_customers"],
        node_window_s=out["node_window_us"] / 1e6,
    )


def node_rate_beliefs(
    settings: Settings, planner: Planner, net: Network, stats: Stats, beliefs: Beliefs
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Every node's pedestrian-rate belief ``Gamma(alpha, beta)``: its links' (the paper's),
    and for the planners beyond the paper, with ``HAILFLEET_NODE_WINDOW_RATES`` (on by
    default), updated with the arrivals seen at the node over the time it was watched
    (:func:`app.engine.watched_node_rates`).

    A pickup is an arrival seen at the node too; one made by a passing explorer, outside any
    window, adds to the arrivals without adding watched time, which can only make the node
    look busier than its windows say.
    """
    alpha, beta = beliefs.node_rates(net.link_origin)
    evidence = node_evidence(settings, planner, stats)
    if evidence is None:
        return alpha, beta
    return watched_node_rates(alpha, beta, *evidence)


def node_evidence(
    settings: Settings, planner: Planner, stats: Stats
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None:
    """The arrivals seen at each node and the time it was watched, as
    :func:`app.engine.forecast` takes them (``node_arrivals``, ``node_window_s``); None for the
    paper's planners (:data:`app.engine.PAPER_PLANNERS`) and when ``HAILFLEET_NODE_WINDOW_RATES`` is
    off."""
    if planner in PAPER_PLANNERS or not settings.node_window_rates:
        return None
    return stats.customers + stats.non_customers, stats.node_window_s


def evidence_times(net: Network, stats: Stats) -> npt.NDArray[np.float64]:
    """Event time of each node's newest evidence (NaN: none): the latest of its node windows
    and of the counts on its outgoing links, which are what its posterior learns from."""
    out = stats.node_last_s.astype(np.float64, copy=True)
    links = stats.link_last_s
    seen = ~np.isnan(links)
    np.fmax.at(out, net.link_origin[seen], links[seen])
    return out


def planner_prior(settings: Settings, planner: Planner, net: Network, stats: Stats) -> Prior:
    """The prior `planner` plans with on `net`: :func:`app.engine.planning_prior` of
    :func:`prior_of` (pooled for the pooled planners)."""
    return planning_prior(
        planner,
        prior_of(settings, net),
        pedestrians=stats.pedestrians,
        window_s=stats.window_s,
        customers=stats.customers,
        non_customers=stats.non_customers,
    )


def beliefs_of(prior: Prior, stats: Stats) -> Beliefs:
    """Posteriors: the prior plus the sufficient statistics."""
    return Beliefs(
        link_alpha=prior.link_alpha + stats.pedestrians,
        link_beta=prior.link_beta + stats.window_s,
        node_a=prior.fraction_a + stats.customers,
        node_b=prior.fraction_b + stats.non_customers,
    )


def replan_due(planned: int, placed: int) -> bool:
    """Whether a horizon's plan, made when `planned` vehicles had a position, is made again now
    that `placed` have one: once the fleet has grown by a quarter (and at least one vehicle).

    A fleet that comes online one shuttle at a time then costs a number of plans per horizon
    that grows with the logarithm of its size, not with its size (200 shuttles: 20 plans, not
    200); up to five vehicles every newcomer is planned for.  Vehicles beyond the plan explore
    until it is made again.

    Examples
    --------
    >>> [n for n in range(1, 20) if replan_due(n - 1, n)]
    [1, 2, 3, 4, 5]
    >>> replan_due(5, 6), replan_due(5, 7)
    (False, True)
    """
    return placed >= planned + max(1, math.ceil(planned / 4))


def fit_plan(
    plan: npt.ArrayLike, held: npt.ArrayLike, expected: npt.ArrayLike
) -> npt.NDArray[np.int64]:
    """The horizon's plan cut down to the free vehicles, keeping the slots they hold.

    A plan can want more waiting vehicles than are free (waiting vehicles left to serve).  The
    slots given up are open ones (no free vehicle holds them: the vacated ones), those with the
    fewest `expected` customers first (then the highest node index), so that no vehicle
    waiting at its slot is moved to fill another.  Every free vehicle holds at most one slot,
    so the open ones always suffice.

    Parameters
    ----------
    plan : array_like of int, shape (N,)
        Vehicles the plan wants waiting at each node.
    held : array_like of int, shape (V,)
        For each free vehicle, the node of the slot it holds, or -1.
    expected : array_like, shape (N,)
        Expected customers (any positive scale) ranking the open slots.

    Examples
    --------
    Vehicles wait at nodes 0 and 2; the one at node 0 leaves to serve:

    >>> fit_plan([1, 0, 1], [2], [5.0, 0.0, 1.0]).tolist()
    [0, 0, 1]
    """
    want = np.array(plan, dtype=np.int64)
    h = np.asarray(held, dtype=np.int64)
    taken = np.minimum(np.bincount(h[h >= 0], minlength=want.size), want)
    excess = int(want.sum()) - h.size
    rank = np.asarray(expected, dtype=np.float64)
    for n in np.lexsort((-np.arange(want.size), rank)):
        if excess <= 0:
            break
        give = min(excess, int(want[n] - taken[n]))
        want[n] -= give
        excess -= give
    return want


@dataclass(frozen=True, slots=True)
class Current:
    """What :meth:`Dispatcher.refresh` made current: the horizon's plan, on which network."""

    plan: PlanRow
    network_id: int
    net: Network
    horizon: int


class Dispatcher:
    """Plans, assignments and the posterior reads, over any :class:`app.store.Stores`.

    Parameters
    ----------
    ctx : Context
        Settings, metrics and the store factory of the process.
    true_counts : callable, optional
        ``true_counts(horizon) -> {node id: customers}``: the horizon's actual arrivals.  When
        given, plans use the paper's oracle planner (expected value with the true counts) in
        place of the configured one; only a simulation can know them.
    """

    def __init__(self, ctx: Context, *, true_counts: TrueCounts | None = None) -> None:
        self.ctx = ctx
        self.stores = ctx.stores
        self.horizon_s = ctx.settings.horizon_s
        self.true_counts = true_counts
        self.planner: Planner = "oracle" if true_counts is not None else ctx.settings.planner

    # -- horizons and plans --------------------------------------------------------------

    def current_horizon(self, store: Store) -> int:
        return self._horizon_at(store.state().clock)

    def _horizon_at(self, clock: float) -> int:
        return math.floor(clock / self.horizon_s)

    def _ensure_plan(self) -> Current | None:
        """The current horizon's plan, computed here if no other worker is computing it; None
        while one is (:meth:`wait_for_plan`, then ask again)."""
        while True:
            with self.stores.read() as store:
                network_id, net = store.current_network()
                horizon = self.current_horizon(store)
                plan = store.plan(network_id, horizon)
                if _standing(plan, store):
                    return Current(plan, network_id, net, horizon)
            with self.stores.plan_lock(network_id, horizon) as held:
                if not held:
                    return None
                claimed = self._claim(network_id, horizon)
                if claimed is None:
                    return None
                if claimed:
                    self._compute_claimed(network_id, net, horizon)
            # Done, or nothing left to do (another worker finished it): read it again.

    def _claim(self, network_id: int, horizon: int) -> bool | None:
        """Claim the horizon's plan, the caller holding its lock (so no other worker is
        computing it): True if claimed (compute it), False if there is nothing to compute, None
        if a claim that cannot be checked stands (wait for it)."""
        now, by = time.time(), _owner()
        with self.stores.write() as store:
            plan = store.plan(network_id, horizon)
            if plan is None:
                eta = self.ctx.settings.eta if self.planner == "chance_constrained" else None
                return store.claim_plan(network_id, horizon, self.planner, eta, by=by, now=now)
            if plan.status == "done":
                # Vehicles appeared after the plan was made (e.g. the first ones to report):
                # plan the horizon again for the larger fleet.  Vehicles coming back from
                # serving do not count: they refill slots, as in the paper.
                due = replan_due(plan.n_vehicles, store.placed_count())
                return due and store.reclaim_plan(plan.id, plan.n_vehicles, by=by, now=now)
            if not _abandoned(plan, now):
                return None
            # Its claimer died mid-computation: take the claim over.
            taken = store.take_over_plan(plan.id, plan.claimed_at, by=by, now=now)
        if taken:
            log.warning(
                "took over the plan of horizon %d claimed by %s, which is gone",
                horizon,
                plan.claimed_by or "an earlier version",
            )
        return taken

    def wait_for_plan(self) -> None:
        """Wait while another worker computes the current horizon's plan: until its lock is
        free (the plan is done or given up, or its claimer is gone); with the plan done, until
        no other worker is assigning (:meth:`try_refresh` found one).  Then ask
        :meth:`try_refresh` again.

        It blocks on the locks (:meth:`Stores.wait_for_plan_lock`,
        :meth:`Stores.wait_for_assigner`) rather than reading the plan over and over: waiters
        cost the database nothing while they wait, however many there are.  It holds no turn
        at the write gate meanwhile (see :mod:`app.deps`).  Only a claim that cannot be
        checked (no owner) is read again every ``_POLL_S`` until its timeout.
        """
        while True:
            with self.stores.read() as store:
                network_id, _net = store.current_network()
                horizon = self.current_horizon(store)
                plan = store.plan(network_id, horizon)
                standing = _standing(plan, store)
            if standing:
                self.stores.wait_for_assigner()
                return
            if (
                plan is not None
                and plan.status == "computing"
                and not _abandoned(plan, time.time())
            ):
                time.sleep(_POLL_S)  # a claim that cannot be checked: its timeout
                continue
            self.stores.wait_for_plan_lock(network_id, horizon)
            return

    def _compute_claimed(self, network_id: int, net: Network, horizon: int) -> None:
        """Compute a plan this worker has claimed; give the claim up if that fails."""
        try:
            self._compute(network_id, net, horizon)
        except BaseException:
            with self.stores.write() as store:
                store.release_plan(network_id, horizon)
            raise

    def _compute(self, network_id: int, net: Network, horizon: int) -> None:
        s = self.ctx.settings
        true_counts = None
        if self.true_counts is not None:
            by_id = self.true_counts(horizon)
            true_counts = np.array([by_id.get(n, 0) for n in net.node_ids], dtype=np.float64)
        with self.stores.write() as store:
            n_free = store.free_placed_count()
            n_placed = store.placed_count()
            # Timed from here: the writer's connection and lock are held (a wait for them is
            # not the plan's computation, which `compute_ms` reports).
            start = time.perf_counter()
            stats, beliefs = current_beliefs(s, self.planner, store, network_id, net)
            chance = self.planner == "chance_constrained"
            evidence = node_evidence(s, self.planner, stats)
            # The chance-constrained costs need the CDF only up to mass eta (and 2 x fleet).
            fc = forecast(
                net,
                beliefs,
                horizon=self.horizon_s,
                min_count=2 * n_free,
                with_cdf=chance,
                mass=s.eta if chance else 1.0 - 1e-9,
                node_arrivals=None if evidence is None else evidence[0],
                node_window_s=None if evidence is None else evidence[1],
            )
            plan = plan_allocation(
                fc,
                planner=self.planner,
                n_vehicles=n_free,
                eta=s.eta,
                true_counts=true_counts,
                hail=hail_of(net, s.customer_wait_s),
                # One stream per (network, horizon, fleet): replicas and replays draw alike.
                rng=np.random.default_rng([s.planner_seed, network_id, horizon, n_placed]),
            )
            elapsed = (time.perf_counter() - start) * 1e3
            self.ctx.metrics.planning.observe(elapsed / 1e3)
            store.finish_plan(
                network_id,
                horizon,
                vehicles=tuple(int(v) for v in plan.vehicles),
                objective=plan.objective,
                expected=tuple(float(m) for m in fc.mean),
                compute_ms=elapsed,
                n_vehicles=n_placed,
            )
            store.lock_assignments()  # the assigners' turn, as try_refresh() takes it
            revision = store.state().fleet_revision
            self._assign(store, net, stats, beliefs, plan.vehicles, horizon, revision)

    # -- assignments ---------------------------------------------------------------------

    def _assign(
        self,
        store: Store,
        net: Network,
        stats: Stats,
        beliefs: Beliefs,
        plan: np.ndarray,
        horizon: int,
        fleet_revision: int,
    ) -> None:
        # The vehicles are read after the state whose `fleet_revision` is recorded: every
        # change up to it is seen, and any later one leaves the assignments stale.
        vehicles = store.vehicles()
        orders = store.orders()
        placed = [v for v in vehicles if v.node_index is not None]
        free = np.array([v.state == "free" for v in placed], dtype=bool)
        slots = np.array(
            [
                o.node_index
                if (o := orders.get(v.id)) is not None
                and o.kind == "wait"
                and o.node_index is not None
                else -1
                for v in placed
            ],
            dtype=np.intp,
        )
        if int(np.sum(plan)) > int(free.sum()):
            alpha, beta = node_rate_beliefs(self.ctx.settings, self.planner, net, stats, beliefs)
            expected = beliefs.node_a / (beliefs.node_a + beliefs.node_b) * alpha / beta
            plan = fit_plan(plan, slots[free], expected)
        nodes = np.array([v.node_index for v in placed], dtype=np.intp)
        # Explorers still driving their route keep it, across horizons too: the paper's
        # greedy online approach gives a vehicle a new route when it has completed the one it
        # has.  The links still ahead count as visits when new routes are planned.
        kept: dict[int, tuple[int, ...]] = {}
        busy = np.zeros(net.n_links)
        for i, v in enumerate(placed):
            o = orders.get(v.id)
            if (
                v.state == "free"
                and o is not None
                and o.kind == "route"
                and not route_done(o.route, v.node_index, v.last_link, net.link_destination)
            ):
                kept[i] = o.route
                ahead = route_ahead(o.route, int(nodes[i]), v.last_link, net.link_destination)
                np.add.at(busy, list(ahead), 1.0)
        result = (
            assign_vehicles(
                net,
                plan,
                nodes,
                free,
                slots,
                beliefs.link_alpha,
                beliefs.link_beta,
                busy_visits=busy,
                needs_route=np.array([i not in kept for i in range(len(placed))], dtype=bool),
            )
            if placed
            else None
        )
        changed: list[OrderRow] = []
        for i, v in enumerate(placed):
            assert result is not None
            kind = ORDER_OF_ASSIGNMENT[result.kind[i]]
            new: tuple[OrderKind, int | None, tuple[int, ...]]
            if kind is None:
                continue  # the order it is driving stands, horizon and version unchanged
            if kind == "wait":
                new = (kind, int(result.slot[i]), ())
            elif kind == "route":
                new = (kind, None, tuple(int(x) for x in net.routes[result.route[i]]))
            else:
                new = (kind, None, ())
            changed.extend(_changed(v.id, horizon, new, orders.get(v.id)))
        for v in vehicles:
            if v.node_index is None:
                changed.extend(_changed(v.id, horizon, ("idle", None, ()), orders.get(v.id)))
        store.put_orders(changed)
        store.mark_assigned(horizon, fleet_revision)

    def fresh(self, *, assign: bool = True, since: int | None = None) -> Current | None:
        """The current plan (and, with `assign`, assignments) if nothing needs bringing up to
        date, else ``None``: one read transaction, no write.

        Most reads find it so (the plan is made once a horizon, and assignments change only
        when the fleet did); they need no turn at the write gate.  ``None`` calls for
        :meth:`refresh`.  `since` as for :meth:`try_refresh`.
        """
        found = self.fresh_or_revision(assign=assign, since=since)
        return found if isinstance(found, Current) else None

    def fresh_or_revision(self, *, assign: bool = True, since: int | None = None) -> Current | int:
        """:meth:`fresh`, or instead of None the fleet revision its read found (what a
        `since` is pinned to), from the same snapshot."""
        with self.stores.read() as store:
            network_id, net = store.current_network()
            state = store.state()
            horizon = self._horizon_at(state.clock)
            plan = store.plan(network_id, horizon)
            if not _standing(plan, store) or (assign and _stale(state, horizon, since)):
                return state.fleet_revision
            return Current(plan, network_id, net, horizon)

    def fleet_revision(self) -> int:
        """The fleet's revision now (what a `since` is pinned to)."""
        with self.stores.read() as store:
            return store.state().fleet_revision

    def refresh(self, *, assign: bool = True, since: int | None = None) -> Current:
        """Make the plan and the stored assignments current, in transactions of its own.

        :meth:`try_refresh`, waiting (:meth:`wait_for_plan`) while another worker computes the
        horizon's plan.  Read the result afterwards, in a transaction begun after this returns.
        Without `since`, the assignments must reflect the fleet as it is when this begins.
        """
        if assign and since is None:
            since = self.fleet_revision()
        while (current := self.try_refresh(assign=assign, since=since)) is None:
            self.wait_for_plan()
        return current

    def try_refresh(self, *, assign: bool = True, since: int | None = None) -> Current | None:
        """Make the plan and the stored assignments current, unless another worker is
        computing the horizon's plan (None: :meth:`wait_for_plan`, then try again).

        It opens transactions of its own (the plan claim must be committed before the plan is
        computed, for other workers to see it): the horizon's plan is computed if nobody has,
        and with `assign` the fleet's changes since the last assignment are applied.  Read the
        result afterwards, in a transaction begun after this returns.

        Parameters
        ----------
        assign
            Bring the assignments up to date too (else only the plan).
        since
            With `assign`: the fleet revision the assignments must reflect at least, the one
            the caller saw before it asked (default: the fleet's revision when it is read
            here).  Changes made since then may or may not be reflected: under a fleet that
            changes all the time, a reader then waits for the assigner at work and at most
            one more (the first to read the fleet after `since`), not for the fleet to
            stand still.

        Returns
        -------
        Current or None
            The horizon's plan, on which network; None while another worker computes it or
            assigns.
        """
        current = self._ensure_plan()
        if current is None or not assign:
            return current
        net, horizon = current.net, current.horizon
        with self.stores.read() as store:
            stale = _stale(store.state(), horizon, since)
        if stale:
            with self.stores.write() as store:
                # Another assigner at work (another request or worker): give the turn and the
                # connection back (None: wait, then ask again), rather than hold them, and
                # keep reports from them, while it works.  Reports go on meanwhile either way:
                # the state row is not held.
                if not store.lock_assignments(wait=False):
                    return None
                state = store.state()
                if _stale(state, horizon, since):
                    stats, beliefs = current_beliefs(
                        self.ctx.settings, self.planner, store, current.network_id, net
                    )
                    vehicles = np.array(current.plan.vehicles, dtype=np.int64)
                    self._assign(
                        store, net, stats, beliefs, vehicles, horizon, state.fleet_revision
                    )
        return current

    def assignment_if_current(
        self, store: Store, view: AssignmentView, vehicle_id: str
    ) -> AssignmentPublic | None:
        """The vehicle's order from `view`, if nothing needs bringing up to date (None: go the
        long way, :meth:`refresh` then :meth:`assignment`).

        It is what :meth:`fresh` and :meth:`assignment` together answer, decided on one
        snapshot: the assignments were made for the clock's horizon, after the vehicle's own
        last change that can change them (``view.changed_revision``: other vehicles' changes
        since are assigned by the next read that needs them), and that horizon's plan is done
        and stands for the placed fleet.
        """
        horizon = self._horizon_at(view.state.clock)
        if _stale(view.state, horizon, view.changed_revision):
            return None
        if view.plan_status != "done" or view.plan_vehicles is None:
            return None
        if replan_due(view.plan_vehicles, view.placed):
            return None
        net = store.network(view.network_id)
        return self._public(vehicle_id, view.order, horizon, net)

    def assignment(self, store: Store, current: Current, vehicle_id: str) -> AssignmentPublic:
        """The vehicle's order as stored (current once :meth:`refresh` returned `current`)."""
        order = store.order(vehicle_id)
        if order is None and store.vehicle(vehicle_id) is None:
            raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
        return self._public(vehicle_id, order, current.horizon, current.net)

    def assignments(
        self, store: Store, current: Current, *, known: Mapping[str, int] | None = None
    ) -> list[AssignmentPublic]:
        """Every vehicle's order as stored, by vehicle id.

        With `known` (vehicle id -> version), only the orders whose version differs.
        """
        orders = store.orders()
        out = []
        for v in store.vehicles():
            o = orders.get(v.id)
            if known is not None and known.get(v.id) == (0 if o is None else o.version):
                continue
            out.append(self._public(v.id, o, current.horizon, current.net))
        return out

    def _public(
        self, vehicle_id: str, order: OrderRow | None, horizon: int, net: Network
    ) -> AssignmentPublic:
        """`order` as the API shows it; no order yet is "idle" in the current `horizon`."""
        if order is None:
            order = OrderRow(vehicle_id, horizon, "idle", None, (), 0)
        return AssignmentPublic(
            vehicle_id=vehicle_id,
            horizon=order.horizon,
            horizon_start=order.horizon * self.horizon_s,
            horizon_end=(order.horizon + 1) * self.horizon_s,
            kind=order.kind,
            node=None if order.node_index is None else net.node_ids[order.node_index],
            route=[net.link_ids[i] for i in order.route],
            version=order.version,
        )

    def plan(self, store: Store, current: Current) -> PlanPublic:
        """The plan `current` holds, with the priors it was planned under."""
        plan, net, horizon = current.plan, current.net, current.horizon
        pooled = None
        if self.planner in POOLED_PLANNERS:
            stats = store.stats(current.network_id, net)
            prior = planner_prior(self.ctx.settings, self.planner, net, stats)
            pooled = PriorPublic(**asdict(prior))
        counts = plan.vehicles
        return PlanPublic(
            horizon=horizon,
            horizon_start=horizon * self.horizon_s,
            horizon_end=(horizon + 1) * self.horizon_s,
            planner=plan.planner,
            eta=plan.eta,
            vehicles={net.node_ids[i]: int(c) for i, c in enumerate(counts) if c},
            objective=plan.objective,
            compute_ms=plan.compute_ms,
            prior=PriorPublic(**asdict(prior_of(self.ctx.settings, net))),
            pooled_prior=pooled,
            half_life_s=self.ctx.settings.half_life_s,
        )

    # -- posterior reads -----------------------------------------------------------------

    def _beliefs(self, store: Store) -> tuple[Network, Stats, Beliefs]:
        network_id, net = store.current_network()
        stats, beliefs = current_beliefs(self.ctx.settings, self.planner, store, network_id, net)
        return net, stats, beliefs

    def link_posteriors(self, store: Store) -> list[LinkPosteriorPublic]:
        net, stats, bel = self._beliefs(store)
        mean, var = gamma_mean_var(bel.link_alpha, bel.link_beta)
        return [
            LinkPosteriorPublic(
                link=net.link_ids[i],
                alpha=float(bel.link_alpha[i]),
                beta=float(bel.link_beta[i]),
                mean=float(mean[i]),
                variance=float(var[i]),
                pedestrians=float(stats.pedestrians[i]),
                observed_s=float(stats.window_s[i]),
                last_count_time=_time_or_none(stats.link_last_s[i]),
            )
            for i in range(net.n_links)
        ]

    def node_posteriors(self, store: Store) -> list[NodePosteriorPublic]:
        net, stats, bel = self._beliefs(store)
        alpha, beta = node_rate_beliefs(self.ctx.settings, self.planner, net, stats, bel)
        mean, var = gamma_mean_var(alpha, beta)
        a, b = bel.node_a, bel.node_b
        frac = a / (a + b)
        seen = evidence_times(net, stats)
        clock = store.state().clock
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
                customers=float(stats.customers[i]),
                non_customers=float(stats.non_customers[i]),
                observed_s=float(stats.node_window_s[i]),
                evidence_time=_time_or_none(seen[i]),
                evidence_age_s=_age(clock, seen[i]),
            )
            for i in range(net.n_nodes)
        ]

    def forecast(self, store: Store, node_id: str, max_count: int) -> ForecastPublic:
        net, stats, bel = self._beliefs(store)
        try:
            n = net.node_index(node_id)
        except ValueError:
            raise NotFound(f"no node {node_id!r}", field="node_id") from None
        if not 0 <= max_count <= 1000:
            raise Invalid("max_count must be in [0, 1000]", field="max_count")
        alpha, beta = node_rate_beliefs(self.ctx.settings, self.planner, net, stats, bel)
        args = (alpha[n], beta[n], bel.node_a[n], bel.node_b[n], self.horizon_s, max_count)
        return ForecastPublic(
            node=node_id,
            horizon_s=self.horizon_s,
            pmf=arrival_pmf(*args).tolist(),
            cdf=arrival_cdf(*args).tolist(),
            evidence_age_s=_age(store.state().clock, evidence_times(net, stats)[n]),
            half_life_s=self.ctx.settings.half_life_s,
        )


def _stale(state: StateRow, horizon: int, since: int | None = None) -> bool:
    """Whether the stored assignments were made for another horizon than `horizon`, or before
    the fleet's revision `since` (default: its last change)."""
    wanted = state.fleet_revision if since is None else min(since, state.fleet_revision)
    return state.assigned_revision < wanted or state.assigned_horizon != horizon


def _changed(
    vehicle_id: str,
    horizon: int,
    new: tuple[OrderKind, int | None, tuple[int, ...]],
    old: OrderRow | None,
) -> list[OrderRow]:
    """The vehicle's `new` order as a row to store (its version bumped), unless it is its
    `old` one."""
    kind, node, route = new
    if old is None:
        return [OrderRow(vehicle_id, horizon, kind, node, route, 1)]
    if (old.horizon, old.kind, old.node_index, old.route) != (horizon, kind, node, route):
        return [OrderRow(vehicle_id, horizon, kind, node, route, old.version + 1)]
    return []


def _time_or_none(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def _age(clock: float, time: float) -> float | None:
    # Evidence from ahead of the clock (a vehicle ahead of the quorum) is as new as it gets.
    return None if math.isnan(time) else max(0.0, float(clock - time))
