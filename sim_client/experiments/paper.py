"""``hailfleet-sim experiment paper``: the paper's three experiments, end to end.

1. Estimation (figure rate_convergence): the mean squared error between true and estimated
   customer arrival rates over the hour for the sensing, expected-value, chance-constrained
   (eta 0.9) and oracle planners, and the stationary counter.
2. Ride hailing (figure cc_eta): fraction of customers served and the maximum horizon cost,
   mean and standard deviation over runs, for sensing, expected value, oracle and
   chance-constrained at each eta.
3. Planner comparison (figure cc_vs_ev): see :mod:`sim_client.experiments._planner_comparison`.

Experiments 1 and 2 share their episodes: one episode is one (planner, eta, run index) on the
simulated campus.  Seeds come from ``numpy.random.SeedSequence(seed)``: its first child seeds
the planner comparison, its second is spawned into one child per run index, and that child's
two children seed the run's world (pedestrians) and draw its ten routes (the paper's "ten
randomly chosen routes", drawn afresh for every run; ``scenario_seed`` fixes them instead).
Every planner of a run index gets the same world seed and routes, so the planners face the
same pedestrians.  Episodes fan
out with joblib (loky processes, or a Dask cluster through joblib's ``dask`` backend); results
come back in submission order, so the output does not depend on the backend or job count.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final, TypeVar

import numpy as np

from app.engine import PAPER_PLANNERS, PLANNERS, Prior
from app.engine._validation import integer
from sim_client.experiments._planner_comparison import DEFAULT_STDS, planner_comparison
from sim_client.options import DispatchOptions, show_progress
from sim_client.scenarios import scenario as make_scenario

__all__ = [
    "ETAS",
    "EXPERIMENTS",
    "OUR_PLANNERS",
    "EpisodeFn",
    "EpisodeSpec",
    "PaperConfig",
    "episode_specs",
    "run_episode",
    "run_paper",
    "write_outputs",
]

EXPERIMENTS: Final[tuple[str, ...]] = ("estimation", "ride_hailing", "planner_comparison")
ETAS: Final[tuple[float, ...]] = (0.1, 0.3, 0.5, 0.7, 0.9, 0.99)
ESTIMATION_STRATEGIES: Final[tuple[str, ...]] = (
    "sensing",
    "expected_value",
    "chance_constrained",
    "oracle",
    "stationary_counter",
)
_BASELINES: Final[tuple[str, ...]] = ("sensing", "expected_value", "oracle")
OUR_PLANNERS: Final[tuple[str, ...]] = tuple(p for p in PLANNERS if p not in PAPER_PLANNERS)
"""The engine's planners beyond the paper's, run by default in the ride-hailing experiment."""
_SCENARIOS: Final[tuple[str, ...]] = ("paper-campus", "mit-tech-square")
# Optional per-episode diagnostics, summarised when every episode reports them.
_DIAGNOSTICS: Final[tuple[str, ...]] = (
    "waiting_vehicles",
    "waiting_first_horizon",
    "waiting_at_customer_origins",
    "waiting_vehicle_min",
    "exploring_vehicle_min",
    "customer_origins_undriven",
    "customer_origins_unwatched",
)
_EPISODE_KEYS: Final[tuple[str, ...]] = (
    "served_fraction",
    "max_cost",
    "mse_times_s",
    "mse",
    "stationary_mse",
)


@dataclass(frozen=True)
class EpisodeSpec:
    """One simulated hour: a planner (and its eta) on run `run`'s pedestrians.

    Attributes
    ----------
    planner : str
        ``"sensing"``, ``"expected_value"``, ``"chance_constrained"`` or ``"oracle"``.
    eta : float or None
        Risk threshold, for the chance-constrained planner only.
    run : int
        Run index; every planner of one run index gets the same world seed and
        `scenario_seed`.
    entropy, spawn_key : int, tuple of int
        The world's ``SeedSequence``; :meth:`seed_sequence` rebuilds it.
    scenario : str
        Scenario name.
    scenario_seed : int
        Seed of the scenario's routes (``paper_campus_scenario(seed=...)``); the campus
        network itself is always the same.
    waiting_link_counts : bool
        The world's what-if sensor (:class:`sim_client.world.World`): waiting vehicles also
        report the link counts of their node's outgoing links.
    prior : tuple of float
        ``(link_alpha, link_beta, fraction_a, fraction_b)``: the prior of the dispatcher and
        of the world's stationary counter alike (:func:`episode_specs` sets the experiment's;
        the default is the flat prior).
    customer_fraction : float
        Customer fraction of the scenario's three customer routes.
    planner_seed : int
        Seed of the dispatcher's own draws (the Thompson planner's), from the run's seed
        sequence: the same for every planner of a run, independent of its pedestrians.
    """

    planner: str
    eta: float | None
    run: int
    entropy: int
    spawn_key: tuple[int, ...]
    scenario: str = "paper-campus"
    scenario_seed: int = 0
    waiting_link_counts: bool = False
    prior: tuple[float, float, float, float] = (1.0, 60.0, 1.0, 1.0)
    customer_fraction: float = 0.5
    planner_seed: int = 0

    def seed_sequence(self) -> np.random.SeedSequence:
        """A new ``SeedSequence`` for the world's generator, the same on every call.

        A new object each time: ``Generator.spawn`` advances the sequence it was built from,
        so a shared one would give the next planner of the run different pedestrians.

        Returns
        -------
        numpy.random.SeedSequence
        """
        return np.random.SeedSequence(self.entropy, spawn_key=self.spawn_key)


EpisodeFn = Callable[[EpisodeSpec], Mapping[str, Any]]


@dataclass(frozen=True, kw_only=True)
class PaperConfig:
    """What to run.

    Attributes
    ----------
    runs : int
        Runs (pedestrian draws) per planner, ``>= 1``.
    seed : int
        Root seed, ``>= 0``.
    experiments : tuple of str
        A non-empty subset of :data:`EXPERIMENTS`.
    scenario : str
        Scenario of the episodes (``"paper-campus"``).
    scenario_seed : int or None
        None (default): every run draws its own ten routes from its seed.  An integer fixes
        the routes of every run (``paper_campus_scenario(seed=scenario_seed)``).
    etas : tuple of float
        Chance-constrained risk thresholds of the ride-hailing experiment.
    estimation_eta : float
        The chance-constrained planner's eta in the estimation experiment.
    samples : int
        Sampled arrival vectors per standard deviation in the planner comparison.
    stds : tuple of float
        Standard deviations of the planner comparison.
    waiting_link_counts : bool
        Give waiting vehicles the what-if sensor of
        :class:`sim_client.world.World` (default: the paper's sensors only).
    prior_link_alpha, prior_link_beta, prior_fraction_a, prior_fraction_b : float
        The prior, as :class:`sim_client.options.DispatchOptions` takes it: by default
        (``prior_link_alpha=None``) derived by :func:`app.engine.exploring_prior` from the
        scenario's network, its horizon and `estimation_eta`, and the same for every planner
        and eta of the experiment, so that their runs differ in the planner only.
    customer_fraction : float
        Customer fraction of the three customer routes (0.5; see
        :func:`sim_client.world.random_routes_scenario`).
    planners : tuple of str
        Planners beyond the paper's for the ride-hailing experiment (default
        :data:`OUR_PLANNERS`, all of them), paired with the paper's on the same runs.
    """

    runs: int = 100
    seed: int = 0
    experiments: tuple[str, ...] = EXPERIMENTS
    scenario: str = "paper-campus"
    scenario_seed: int | None = None
    etas: tuple[float, ...] = ETAS
    estimation_eta: float = 0.9
    samples: int = 1000
    stds: tuple[float, ...] = field(default=DEFAULT_STDS)
    waiting_link_counts: bool = False
    prior_link_alpha: float | None = None
    prior_link_beta: float = 60.0
    prior_fraction_a: float = 1.0
    prior_fraction_b: float = 1.0
    customer_fraction: float = 0.5
    planners: tuple[str, ...] = OUR_PLANNERS

    def options(self) -> DispatchOptions:
        """The dispatcher's prior and sensors (eta: `estimation_eta`, the prior rule's)."""
        return DispatchOptions(
            eta=self.estimation_eta,
            prior_link_alpha=self.prior_link_alpha,
            prior_link_beta=self.prior_link_beta,
            prior_fraction_a=self.prior_fraction_a,
            prior_fraction_b=self.prior_fraction_b,
            waiting_link_counts=self.waiting_link_counts,
        )

    def prior(self) -> Prior:
        """The prior every episode's dispatcher and stationary counter start from."""
        sc = make_scenario(self.scenario)
        return self.options().prior(sc.network(), sc.horizon_s)

    def __post_init__(self) -> None:
        for name in ("runs", "samples"):
            integer(getattr(self, name), name, low=1, allow_numpy=False)
        integer(self.seed, "seed", allow_numpy=False)
        if self.scenario_seed is not None:
            integer(self.scenario_seed, "scenario_seed", allow_numpy=False)
        if not self.experiments or any(e not in EXPERIMENTS for e in self.experiments):
            raise ValueError(
                f"experiments must be a non-empty subset of {EXPERIMENTS}, got {self.experiments}"
            )
        if len(set(self.experiments)) != len(self.experiments):
            raise ValueError(f"experiments must not repeat, got {self.experiments}")
        if self.scenario not in _SCENARIOS:
            raise ValueError(f"scenario must be one of {_SCENARIOS}, got {self.scenario!r}")
        etas = (*self.etas, self.estimation_eta)
        if not self.etas or not all(isinstance(e, float) and 0.0 < e < 1.0 for e in etas):
            raise ValueError(f"etas and estimation_eta must be floats in (0, 1), got {etas}")
        if len({_eta_key(e) for e in self.etas}) != len(self.etas):
            raise ValueError(f"etas must be distinct, got {self.etas}")
        if any(p not in OUR_PLANNERS for p in self.planners) or len(set(self.planners)) != len(
            self.planners
        ):
            raise ValueError(
                f"planners must be distinct planners of {OUR_PLANNERS}, got {self.planners}"
            )
        f = self.customer_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 < f <= 1.0:
            raise ValueError(f"customer_fraction must be in (0, 1], got {f!r}")
        self.options()  # validates the prior's fields

    def to_dict(self) -> dict[str, Any]:
        """The ``config`` block of ``results.json``."""
        return {
            "runs": self.runs,
            "seed": self.seed,
            "experiments": list(self.experiments),
            "scenario": self.scenario,
            "scenario_seed": self.scenario_seed,
            "etas": list(self.etas),
            "estimation_eta": self.estimation_eta,
            "samples": self.samples,
            "stds": list(self.stds),
            "waiting_link_counts": self.waiting_link_counts,
            # Our planners' node rates learn from watched time unless that sensor is on.
            "node_window_rates": not self.waiting_link_counts,
            "customer_fraction": self.customer_fraction,
            "planners": list(self.planners),
            "prior_rule": "exploring" if self.prior_link_alpha is None else "given",
            "prior": asdict(self.prior()),
        }


def _eta_key(eta: float) -> str:
    return f"{eta:g}"


def _planner_configs(config: PaperConfig) -> list[tuple[str, float | None]]:
    wanted: list[tuple[str, float | None]] = []
    if "ride_hailing" in config.experiments:
        wanted += [(p, None) for p in _BASELINES]
        wanted += [("chance_constrained", e) for e in config.etas]
        wanted += [(p, None) for p in config.planners]
    if "estimation" in config.experiments:
        wanted += [
            ("sensing", None),
            ("expected_value", None),
            ("chance_constrained", config.estimation_eta),
            ("oracle", None),
        ]
    seen: set[tuple[str, str]] = set()
    unique = []
    for planner, eta in wanted:
        key = (planner, "" if eta is None else _eta_key(eta))
        if key not in seen:
            seen.add(key)
            unique.append((planner, eta))
    return unique


def episode_specs(config: PaperConfig) -> list[EpisodeSpec]:
    """Every episode the configured experiments need, in a fixed order.

    Parameters
    ----------
    config : PaperConfig
        What to run.

    Returns
    -------
    list of EpisodeSpec
        Grouped by planner configuration, then run index; empty if only the planner
        comparison is configured.

    Examples
    --------
    >>> specs = episode_specs(PaperConfig(runs=2, experiments=("estimation",)))
    >>> [(s.planner, s.run) for s in specs][:3]
    [('sensing', 0), ('sensing', 1), ('expected_value', 0)]
    >>> specs[0].spawn_key == specs[2].spawn_key != specs[1].spawn_key
    True
    """
    configs = _planner_configs(config)
    if not configs:
        return []
    p = config.prior()
    prior = (p.link_alpha, p.link_beta, p.fraction_a, p.fraction_b)
    world_seeds = []
    route_seeds = []
    planner_seeds = []
    for run_seed in np.random.SeedSequence(config.seed).spawn(2)[1].spawn(config.runs):
        world, routes, planner = run_seed.spawn(3)
        world_seeds.append(world)
        planner_seeds.append(int(planner.generate_state(1)[0]))
        route_seeds.append(
            int(routes.generate_state(1)[0])
            if config.scenario_seed is None
            else config.scenario_seed
        )
    return [
        EpisodeSpec(
            planner=planner,
            eta=eta,
            run=run,
            entropy=config.seed,
            spawn_key=tuple(int(k) for k in world_seeds[run].spawn_key),
            scenario=config.scenario,
            scenario_seed=route_seeds[run],
            waiting_link_counts=config.waiting_link_counts,
            prior=prior,
            customer_fraction=config.customer_fraction,
            planner_seed=planner_seeds[run],
        )
        for planner, eta in configs
        for run in range(config.runs)
    ]


def run_episode(spec: EpisodeSpec) -> dict[str, Any]:
    """Simulate one episode in process and summarise it.

    Parameters
    ----------
    spec : EpisodeSpec
        Which planner, eta and pedestrians.

    Returns
    -------
    dict
        ``served_fraction``, ``max_cost``, ``customers``, ``served``, ``mse_times_s``,
        ``mse`` and ``stationary_mse`` of the episode's :class:`EpisodeResult`, and two
        diagnostics of its plans: ``waiting_vehicles`` (vehicles the plan keeps waiting,
        mean over horizons), ``waiting_first_horizon`` (the same in the first horizon) and
        ``waiting_at_customer_origins`` (the share of those waiting
        at an origin of a customer-carrying route; NaN if none waited), and the fleet's
        vehicle-minutes under wait orders and exploration routes (``waiting_vehicle_min``,
        ``exploring_vehicle_min``, from :attr:`EpisodeResult.vehicle_s`).
    """
    from sim_client.transports.inprocess import InProcessTransport
    from sim_client.world import World

    scenario = make_scenario(
        spec.scenario, seed=spec.scenario_seed, customer_fraction=spec.customer_fraction
    )
    prior = Prior(*spec.prior)
    world = World(
        scenario,
        rng=np.random.default_rng(spec.seed_sequence()),
        prior=prior,
        waiting_link_counts=spec.waiting_link_counts,
    )
    transport = InProcessTransport(
        scenario.network_data,
        planner=spec.planner,
        eta=0.9 if spec.eta is None else spec.eta,
        horizon_s=scenario.horizon_s,
        route_links=scenario.route_links,
        true_counts=world.true_customer_counts if spec.planner == "oracle" else None,
        settings={
            "prior_link_alpha": prior.link_alpha,
            "prior_link_beta": prior.link_beta,
            "prior_fraction_a": prior.fraction_a,
            "prior_fraction_b": prior.fraction_b,
            "customer_wait_s": scenario.wait_s,
            "planner_seed": spec.planner_seed,
        },
    )
    try:
        result = world.run(transport)
        posteriors = {str(p["node"]): p for p in transport.node_posteriors()}
    finally:
        transport.close()
    origins = {r.origin for r in scenario.routes if r.customer_fraction > 0.0}
    # At the hour's end: customer origins none of whose outgoing links was driven (their node
    # posterior is still the prior's: rate beta the link prior's, to rounding), and those never
    # observed at the node (no pickup, no non-customer counted).
    undriven = sum(
        math.isclose(posteriors[n]["beta"], prior.link_beta, rel_tol=1e-9) for n in origins
    )
    unwatched = sum(
        posteriors[n]["customers"] + posteriors[n]["non_customers"] == 0 for n in origins
    )
    waiting = [sum(plan.values()) for plan in result.plans]
    at_origins = sum(v for plan in result.plans for n, v in plan.items() if n in origins)
    return {
        "waiting_vehicles": float(np.mean(waiting)) if waiting else math.nan,
        "waiting_first_horizon": float(waiting[0]) if waiting else math.nan,
        "waiting_at_customer_origins": at_origins / sum(waiting) if sum(waiting) else math.nan,
        "customer_origins_undriven": undriven / len(origins) if origins else math.nan,
        "customer_origins_unwatched": unwatched / len(origins) if origins else math.nan,
        "waiting_vehicle_min": result.vehicle_s["waiting"] / 60.0,
        "exploring_vehicle_min": result.vehicle_s["exploring"] / 60.0,
        "served_fraction": float(result.served_fraction),
        "max_cost": float(result.max_cost),
        "customers": int(result.customers),
        "served": int(result.served),
        "mse_times_s": [float(t) for t in result.mse_times_s],
        "mse": [float(x) for x in result.mse],
        "stationary_mse": [float(x) for x in result.stationary_mse],
    }


def _check_jobs(n_jobs: int, backend: str, scheduler: str | None) -> None:
    integer(n_jobs, "n_jobs", low=1, allow_numpy=False)
    if backend not in ("loky", "dask"):
        raise ValueError(f"backend must be 'loky' or 'dask', got {backend!r}")
    if backend == "dask" and not scheduler:
        raise ValueError("scheduler (a Dask scheduler address) is required with backend 'dask'")
    if backend == "loky" and scheduler:
        raise ValueError("scheduler is only used with backend 'dask'")


_Spec = TypeVar("_Spec")


def _run_episodes(
    specs: Sequence[_Spec],
    episode_fn: Callable[[_Spec], Mapping[str, Any]],
    *,
    n_jobs: int,
    backend: str,
    scheduler: str | None,
    progress: bool,
) -> list[Mapping[str, Any]]:
    import joblib
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    client = None
    if backend == "dask":
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ValueError(
                f"backend 'dask' needs dask.distributed, which is not installed ({exc}): "
                "pip install 'hailfleet[dask]'"
            ) from None

        try:
            client = Client(scheduler)  # type: ignore[no-untyped-call,unused-ignore]
        except OSError as exc:
            raise OSError(
                f"scheduler: no Dask scheduler answers at {scheduler} ({exc}): start one "
                "(dask scheduler) or give its address"
            ) from None
    out: list[Mapping[str, Any]] = []
    bar = Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        # Drawn on a terminal only: elsewhere a bar would be a stray line in a log.
        disable=not (progress and show_progress(False)),
        redirect_stdout=False,
        redirect_stderr=False,
    )
    try:
        with joblib.parallel_config(backend=backend, n_jobs=n_jobs), bar:
            task = bar.add_task("episodes run", total=len(specs))
            results: Iterable[Mapping[str, Any]] = joblib.Parallel(return_as="generator")(
                joblib.delayed(episode_fn)(spec) for spec in specs
            )
            for result in results:
                out.append(result)
                bar.advance(task)
    finally:
        if client is not None:
            client.close()  # type: ignore[no-untyped-call,unused-ignore]
    return out


def _stats(values: Sequence[float]) -> dict[str, Any]:
    arr = np.asarray(values, dtype=np.float64)
    ok = arr[np.isfinite(arr)]
    runs = [float(x) if math.isfinite(x) else None for x in arr.tolist()]
    if ok.size == 0:
        return {"mean": None, "std": None, "n": 0, "runs": runs}
    return {
        "mean": float(ok.mean()),
        "std": float(ok.std()),
        "n": int(ok.size),
        "runs": runs,
    }


def _paired(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """``a`` relative to ``b`` over paired runs: relative change of the means, paired diff."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size == 0:
        return {"relative": None, "diff_mean": None, "diff_se": None, "n": 0}
    d = x - y
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else None
    mean_b = float(y.mean())
    return {
        "relative": float(x.mean()) / mean_b - 1.0 if mean_b != 0.0 else None,
        "diff_mean": float(d.mean()),
        "diff_se": se,
        "n": int(d.size),
    }


def _check_episode(result: Mapping[str, Any], spec: EpisodeSpec) -> None:
    missing = [k for k in _EPISODE_KEYS if k not in result]
    if missing:
        raise ValueError(f"episode {spec.planner}/{spec.eta}/{spec.run} lacks keys {missing}")


def _aggregate(
    config: PaperConfig, specs: Sequence[EpisodeSpec], episodes: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    by_config: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for spec, result in zip(specs, episodes, strict=True):
        _check_episode(result, spec)
        key = (spec.planner, "" if spec.eta is None else _eta_key(spec.eta))
        by_config.setdefault(key, []).append(result)

    def metric(planner: str, eta: float | None, name: str) -> list[float]:
        key = (planner, "" if eta is None else _eta_key(eta))
        return [float(r[name]) for r in by_config[key]]

    diagnostics = [m for m in _DIAGNOSTICS if all(m in r for r in episodes)]

    def summary(planner: str, eta: float | None) -> dict[str, Any]:
        names = ("served_fraction", "max_cost", *diagnostics)
        return {m: _stats(metric(planner, eta, m)) for m in names}

    out: dict[str, Any] = {}
    if "ride_hailing" in config.experiments:
        ride: dict[str, Any] = {p: summary(p, None) for p in (*_BASELINES, *config.planners)}
        ride["chance_constrained"] = {
            _eta_key(e): summary("chance_constrained", e) for e in config.etas
        }
        out["ride_hailing"] = ride
        ref = 0.9 if any(_eta_key(e) == "0.9" for e in config.etas) else config.etas[-1]
        comparisons: dict[str, Any] = {"eta": ref}
        for other in ("sensing", "expected_value"):
            comparisons[f"chance_constrained_vs_{other}"] = {
                m: _paired(metric("chance_constrained", ref, m), metric(other, None, m))
                for m in ("served_fraction", "max_cost")
            }
        oracle = metric("oracle", None, "served_fraction")
        # The best eta (by mean) against every other, paired: is it best beyond 2 SE?
        means = {
            e: float(np.nanmean(metric("chance_constrained", e, "served_fraction")))
            for e in config.etas
        }
        best = max(config.etas, key=lambda e: means[e])
        comparisons["best_eta"] = {
            "eta": best,
            "vs": {
                _eta_key(e): _paired(
                    metric("chance_constrained", best, "served_fraction"),
                    metric("chance_constrained", e, "served_fraction"),
                )
                for e in config.etas
                if e != best
            },
        }
        comparisons["oracle_vs"] = {
            "sensing": _paired(oracle, metric("sensing", None, "served_fraction")),
            "expected_value": _paired(oracle, metric("expected_value", None, "served_fraction")),
            **{
                f"chance_constrained_{_eta_key(e)}": _paired(
                    oracle, metric("chance_constrained", e, "served_fraction")
                )
                for e in config.etas
            },
        }
        # Every planner against the paper's two, paired by run.
        cc_ref = metric("chance_constrained", ref, "served_fraction")
        comparisons["planners"] = {
            p: {
                "vs_expected_value": _paired(
                    metric(p, None, "served_fraction"),
                    metric("expected_value", None, "served_fraction"),
                ),
                "vs_chance_constrained": _paired(metric(p, None, "served_fraction"), cc_ref),
            }
            for p in ("sensing", "expected_value", "oracle", *config.planners)
        }
        out["comparisons"] = comparisons
    if "estimation" in config.experiments:
        strategies = {
            "sensing": ("sensing", None),
            "expected_value": ("expected_value", None),
            "chance_constrained": ("chance_constrained", config.estimation_eta),
            "oracle": ("oracle", None),
        }
        estimation: dict[str, Any] = {}
        stationary: list[Sequence[float]] = []
        times: list[float] | None = None
        final: dict[str, list[float]] = {}
        for name, (planner, eta) in strategies.items():
            rows = by_config[(planner, "" if eta is None else _eta_key(eta))]
            final[name] = [float(r["mse"][-1]) if r["mse"] else math.nan for r in rows]
            if name == "sensing":
                # The counter watches the pedestrians only: the same in every episode of a run.
                final["stationary_counter"] = [
                    float(r["stationary_mse"][-1]) if r["stationary_mse"] else math.nan
                    for r in rows
                ]
            for r in rows:
                t = [float(x) for x in r["mse_times_s"]]
                if times is None:
                    times = t
                if t != times or len(r["mse"]) != len(t) or len(r["stationary_mse"]) != len(t):
                    raise ValueError("episodes must share one MSE time grid (mse_times_s)")
                stationary.append(r["stationary_mse"])
            mse = np.asarray([r["mse"] for r in rows], dtype=np.float64)
            estimation[name] = {
                "times_s": times,
                "mse_mean": mse.mean(axis=0).tolist(),
                "mse_std": mse.std(axis=0).tolist(),
            }
            if planner == "chance_constrained":
                estimation[name]["eta"] = eta
        # The counter watches the pedestrians only, so every episode's value counts; each run
        # index contributes once per planner, i.e. equally.
        st = np.asarray(stationary, dtype=np.float64)
        estimation["stationary_counter"] = {
            "times_s": times,
            "mse_mean": st.mean(axis=0).tolist(),
            "mse_std": st.std(axis=0).tolist(),
        }
        out["estimation"] = estimation
        # Final errors, paired by run: each planner against sensing, the counter against each.
        out["estimation_comparisons"] = {
            "expected_value_vs_sensing": _paired(final["expected_value"], final["sensing"]),
            "chance_constrained_vs_sensing": _paired(final["chance_constrained"], final["sensing"]),
            **{
                f"stationary_counter_vs_{name}": _paired(final["stationary_counter"], final[name])
                for name in strategies
            },
        }
    return out


def run_paper(
    config: PaperConfig,
    *,
    episode_fn: EpisodeFn = run_episode,
    n_jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the configured experiments and return the ``results.json`` document.

    Parameters
    ----------
    config : PaperConfig
        What to run.
    episode_fn : callable, default run_episode
        Simulates one :class:`EpisodeSpec` and returns its summary (the keys of
        :func:`run_episode`); must be picklable for process backends.
    n_jobs : int, default 1
        Parallel episodes.
    backend : {"loky", "dask"}, default "loky"
        joblib backend: local processes, or a Dask cluster at `scheduler`.
    scheduler : str, optional
        Dask scheduler address (``tcp://host:port``), required with ``backend="dask"``.
    progress : bool, default False
        Show a progress bar on stderr (when it is a terminal): episodes run of all, elapsed
        and remaining time.

    Returns
    -------
    dict
        JSON-ready: ``config``, and per configured experiment ``ride_hailing`` (plus
        ``comparisons``), ``estimation`` and ``planner_comparison``.  A pure function of
        `config` and `episode_fn`.

    Raises
    ------
    ValueError
        If a parallelism argument is invalid (or `backend` is "dask" and dask is not
        installed), or an episode's summary is malformed.
    """
    if not isinstance(config, PaperConfig):
        raise ValueError(f"config must be a PaperConfig, got {type(config).__name__}")
    _check_jobs(n_jobs, backend, scheduler)
    results: dict[str, Any] = {"config": config.to_dict()}
    specs = episode_specs(config)
    if specs:
        episodes = _run_episodes(
            specs,
            episode_fn,
            n_jobs=n_jobs,
            backend=backend,
            scheduler=scheduler,
            progress=progress,
        )
        results.update(_aggregate(config, specs, episodes))
    if "planner_comparison" in config.experiments:
        rng = np.random.default_rng(np.random.SeedSequence(config.seed).spawn(2)[0])
        results["planner_comparison"] = planner_comparison(
            rng=rng, stds=config.stds, n_samples=config.samples
        )
    return results


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def write_outputs(
    results: Mapping[str, Any], out_dir: str | os.PathLike[str], *, notes: str | None = None
) -> list[Path]:
    """Write ``results.json``, the figures and ``report.md`` into `out_dir`.

    Parameters
    ----------
    results : mapping
        As :func:`run_paper` returns.
    out_dir : path
        Created if missing.
    notes : str, optional
        Markdown for the report's "Investigation" section.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    OSError
        If `out_dir` cannot be created or written.
    """
    from sim_client.experiments._figures import write_figures
    from sim_client.experiments._report import write_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    clean = _finite(dict(results))
    path = out / "results.json"
    path.write_text(json.dumps(clean, indent=1, allow_nan=False) + "\n")
    figures = write_figures(clean, out)
    report = write_report(clean, out / "report.md", figures=[f.name for f in figures], notes=notes)
    return [path, *figures, report]
