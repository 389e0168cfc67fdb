"""``hailfleet-sim experiment drift``: static posteriors against forgetting, when demand drifts.

The world's route rates follow a profile over the episode (by default one weekday of the City
of Melbourne's pedestrian counts, 07:00-23:00, an hour of the day per hour of the episode; see
:mod:`sim_client.world._profiles`).  Every run is played twice on the same pedestrians: by a
dispatcher that never forgets (the paper's posteriors) and by one that forgets with a
half-life (``HAILFLEET_HALF_LIFE_S``).  Both plan with the same planner, so each comparison is
a paired difference over runs.

Seeds come from ``numpy.random.SeedSequence(seed)``, spawned into one child per run; a run's
child spawns the world's pedestrians, its routes and the planner's stream, the same for both
arms.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from app.engine import PLANNERS
from app.engine._validation import integer
from app.settings import DEFAULT_PLANNER
from sim_client.experiments._extras import require_figures
from sim_client.options import DispatchOptions

__all__ = [
    "ARMS",
    "DEFAULT_HALF_LIFE_S",
    "DriftConfig",
    "DriftSpec",
    "drift_specs",
    "run_drift",
    "run_drift_episode",
    "write_drift",
]

ARMS: Final[tuple[str, ...]] = ("static", "forgetting")

DEFAULT_HALF_LIFE_S: Final[float] = 3600.0
"""The half-life the experiment and the documentation recommend: one hour, the resolution of
the measured demand profile (docs/experiments/drift.md)."""


@dataclass(frozen=True, kw_only=True)
class DriftConfig:
    """What ``experiment drift`` runs.

    Parameters
    ----------
    runs : int
        Paired runs (each played by both arms).
    seed : int
        Root seed.
    scenario : str
        Network and routes (:mod:`sim_client.scenarios`).
    profile : str
        How route rates change over the episode (:data:`sim_client.world.PROFILES`).
    duration_s : float
        Episode length, seconds (16 h: the diurnal profile's 07:00-23:00 in real time).
    half_life_s : float
        The forgetting arm's half-life, seconds.
    planner : str
        Both arms' planner (the service's default).
    customer_fraction : float
        Customer fraction of the scenario's customer routes.
    """

    runs: int = 20
    seed: int = 0
    scenario: str = "paper-campus"
    profile: str = "diurnal"
    duration_s: float = 16 * 3600.0
    half_life_s: float = DEFAULT_HALF_LIFE_S
    planner: str = DEFAULT_PLANNER
    customer_fraction: float = 0.5

    def __post_init__(self) -> None:
        integer(self.runs, "runs", low=2, allow_numpy=False)  # two at least: a paired SE
        integer(self.seed, "seed", allow_numpy=False)
        for name in ("duration_s", "half_life_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.planner not in PLANNERS or self.planner == "oracle":
            raise ValueError(f"planner must be one of the service's planners, got {self.planner!r}")


@dataclass(frozen=True)
class DriftSpec:
    """One episode: a run index played by one arm."""

    config: DriftConfig
    run: int
    arm: str
    entropy: int
    spawn_key: tuple[int, ...]

    def seeds(self) -> list[np.random.SeedSequence]:
        """The run's three streams: pedestrians, routes, planner."""
        root = np.random.SeedSequence(self.entropy, spawn_key=self.spawn_key)
        return root.spawn(3)


def drift_specs(config: DriftConfig) -> list[DriftSpec]:
    """Every episode of `config`, run by run, static before forgetting."""
    root = np.random.SeedSequence(config.seed)
    runs = root.spawn(config.runs)
    return [
        DriftSpec(config, r, arm, int(root.entropy), tuple(runs[r].spawn_key))  # type: ignore[arg-type]
        for r in range(config.runs)
        for arm in ARMS
    ]


def run_drift_episode(spec: DriftSpec) -> dict[str, Any]:
    """Play one episode in process.

    Returns
    -------
    dict
        ``served_fraction``, ``customers``, ``served``, ``mse_times_s``, ``mse`` (the
        squared error of the service's customer rates against the true rates at each sample
        time, mean over nodes), ``served_per_horizon`` and ``customers_per_horizon``.
    """
    from sim_client.scenarios import scenario as make_scenario
    from sim_client.transports.inprocess import InProcessTransport
    from sim_client.world import World

    c = spec.config
    world_seed, routes_seed, planner_seed = spec.seeds()
    sc = make_scenario(
        c.scenario,
        seed=int(routes_seed.generate_state(1)[0]),
        customer_fraction=c.customer_fraction,
        profile=c.profile,
        duration_s=c.duration_s,
    )
    options = DispatchOptions()
    net = sc.network()
    world = World(sc, rng=np.random.default_rng(world_seed), prior=options.prior(net, sc.horizon_s))
    transport = InProcessTransport(
        sc.network_data,
        planner=c.planner,
        eta=options.eta,
        horizon_s=sc.horizon_s,
        route_links=sc.route_links,
        settings={
            **options.settings(net, sc.horizon_s),
            "customer_wait_s": sc.wait_s,
            "planner_seed": int(planner_seed.generate_state(1)[0]),
            "half_life_s": c.half_life_s if spec.arm == "forgetting" else None,
        },
    )
    try:
        result = world.run(transport)
    finally:
        transport.close()
    n_horizons = math.ceil(c.duration_s / sc.horizon_s)
    served = [0] * n_horizons
    for event in world.trace:
        if event[1] == "pickup":
            h = min(int(event[0] // sc.horizon_s), n_horizons - 1)
            served[h] += 1
    customers = [sum(world.true_customer_counts(h).values()) for h in range(n_horizons)]
    return {
        "served_fraction": float(result.served_fraction),
        "customers": int(result.customers),
        "served": int(result.served),
        "mse_times_s": [float(t) for t in result.mse_times_s],
        "mse": [float(x) for x in result.mse],
        "served_per_horizon": served,
        "customers_per_horizon": customers,
    }


def _paired(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = x - y
    return {
        "ratio": float(x.mean() / y.mean()) if y.mean() != 0 else None,
        "diff_mean": float(d.mean()),
        "diff_se": float(d.std(ddof=1) / math.sqrt(d.size)),
        "n": int(d.size),
    }


def _aggregate(config: DriftConfig, episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    by_arm: dict[str, list[Mapping[str, Any]]] = {arm: [] for arm in ARMS}
    for spec, result in zip(drift_specs(config), episodes, strict=True):
        by_arm[spec.arm].append(result)
    times = by_arm["static"][0]["mse_times_s"]
    for rows in by_arm.values():
        if any(r["mse_times_s"] != times for r in rows):
            raise ValueError("episodes must share one MSE time grid")
    second = np.asarray(times) >= config.duration_s / 2
    out: dict[str, Any] = {"times_s": times, "second_half_from_s": config.duration_s / 2}
    summary: dict[str, dict[str, list[float]]] = {}
    for arm, rows in by_arm.items():
        mse = np.asarray([r["mse"] for r in rows], dtype=np.float64)
        served = [float(r["served_fraction"]) for r in rows]
        late = mse[:, second].mean(axis=1).tolist()
        summary[arm] = {"served": served, "late": late}
        out[arm] = {
            "mse_mean": mse.mean(axis=0).tolist(),
            "mse_std": mse.std(axis=0).tolist(),
            "second_half_mse": {"mean": float(np.mean(late)), "runs": late},
            "served_fraction": {
                "mean": float(np.mean(served)),
                "std": float(np.std(served)),
                "n": len(served),
                "runs": served,
            },
            "served_per_horizon": np.mean([r["served_per_horizon"] for r in rows], 0).tolist(),
            "customers_per_horizon": np.mean(
                [r["customers_per_horizon"] for r in rows], 0
            ).tolist(),
        }
    out["comparisons"] = {
        "second_half_mse": _paired(summary["forgetting"]["late"], summary["static"]["late"]),
        "served_fraction": _paired(summary["forgetting"]["served"], summary["static"]["served"]),
    }
    return out


def run_drift(
    config: DriftConfig,
    *,
    n_jobs: int = 1,
    progress: bool = False,
    episode_fn: Callable[[DriftSpec], Mapping[str, Any]] = run_drift_episode,
) -> dict[str, Any]:
    """Run every episode of `config` and summarise them (``results.json``'s document).

    Parameters
    ----------
    config : DriftConfig
    n_jobs : int
        Parallel episodes (loky processes).
    progress : bool
        Show a progress bar on stderr.
    episode_fn : callable, optional
        Replaces :func:`run_drift_episode` (tests).
    """
    from sim_client.experiments.paper import _run_episodes

    specs = drift_specs(config)
    episodes = _run_episodes(
        specs,
        episode_fn,
        n_jobs=n_jobs,
        backend="loky",
        scheduler=None,
        progress=progress,
    )
    return {"config": asdict(config), "drift": _aggregate(config, episodes)}


def _figures(results: Mapping[str, Any], out: Path) -> list[Path]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    d = results["drift"]
    cfg = results["config"]
    colors = {"static": "tab:gray", "forgetting": "tab:blue"}
    labels = {"static": "static (the paper)", "forgetting": f"forgetting, {cfg['half_life_s']:g} s"}
    paths = []
    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    t = np.asarray(d["times_s"]) / 3600.0
    for arm in ARMS:
        ax.plot(t, d[arm]["mse_mean"], color=colors[arm], label=labels[arm])
    ax.axvline(d["second_half_from_s"] / 3600.0, color="black", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("time (h)")
    ax.set_ylabel("MSE of customer rates ((1/min)^2)")
    ax.set_title(f"Estimation error, {cfg['profile']} demand (mean over {cfg['runs']} runs)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    paths.append(out / "drift_error.png")
    fig.savefig(paths[-1], dpi=120)

    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    h = (np.arange(len(d["static"]["served_per_horizon"])) + 0.5) * 300.0 / 3600.0
    ax.plot(h, d["static"]["customers_per_horizon"], color="black", lw=0.8, label="customers")
    for arm in ARMS:
        ax.plot(h, d[arm]["served_per_horizon"], color=colors[arm], label=labels[arm])
    ax.set_xlabel("time (h)")
    ax.set_ylabel("per horizon (5 min)")
    ax.set_title("Customers and hails served per horizon (mean over runs)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    paths.append(out / "drift_served.png")
    fig.savefig(paths[-1], dpi=120)
    return paths


def _pm(p: Mapping[str, Any], digits: int = 3) -> str:
    return f"{p['diff_mean']:+.{digits}g} ± {2 * p['diff_se']:.{digits}g}"


def write_drift(results: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write ``results.json``, the two figures and ``report.md`` into `out_dir`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d, cfg = results["drift"], results["config"]
    mse, served = d["comparisons"]["second_half_mse"], d["comparisons"]["served_fraction"]
    paths = [out / "results.json"]
    paths[0].write_text(json.dumps(results, indent=1, allow_nan=False) + "\n")
    paths += _figures(results, out)
    ratio_ok = mse["ratio"] is not None and mse["ratio"] <= 0.7
    served_ok = served["diff_mean"] >= 0.0
    lines = [
        "# Drift: static posteriors against forgetting",
        "",
        f"{cfg['runs']} paired runs, seed {cfg['seed']}, scenario {cfg['scenario']}, profile "
        f"{cfg['profile']} over {cfg['duration_s'] / 3600:g} h, planner {cfg['planner']}; "
        f"forgetting at a half-life of {cfg['half_life_s']:g} s. Both arms faced the same "
        "pedestrians in every run; differences are paired by run (± 2 SE).",
        "",
        "| | static (the paper) | forgetting | forgetting - static |",
        "| --- | --- | --- | --- |",
        f"| customer-rate MSE, second half | {d['static']['second_half_mse']['mean']:.4g} | "
        f"{d['forgetting']['second_half_mse']['mean']:.4g} | {_pm(mse)} "
        f"(ratio {mse['ratio']:.3f}) |",
        f"| fraction served | {d['static']['served_fraction']['mean']:.3f} | "
        f"{d['forgetting']['served_fraction']['mean']:.3f} | {_pm(served)} |",
        "",
        f"- Second-half error ratio {mse['ratio']:.3f}: "
        + ("at most 0.7x static's." if ratio_ok else "**above 0.7x static's**."),
        f"- Served, paired: {_pm(served)}: "
        + ("forgetting serves no fewer." if served_ok else "**forgetting serves fewer**."),
        "",
        "![error over time](drift_error.png)",
        "",
        "![served per horizon](drift_served.png)",
        "",
    ]
    paths.append(out / "report.md")
    paths[-1].write_text("\n".join(lines))
    return paths


def _cli(args: argparse.Namespace) -> int:
    require_figures("experiment drift")
    config = DriftConfig(
        runs=args.runs,
        seed=args.seed,
        scenario=args.scenario,
        profile=args.profile,
        duration_s=args.duration_h * 3600.0,
        half_life_s=args.half_life,
        planner=args.planner,
    )
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    results = run_drift(config, n_jobs=jobs, progress=True)
    for path in write_drift(results, args.out):
        print(path, file=sys.stderr)
    return 0
