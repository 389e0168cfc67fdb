"""``hailfleet-sim experiment sensitivity``: the paper's ride-hailing result under other setups.

One setup choice at a time is changed from the base case (the exploring prior, the paper's
sensors, customer fraction 0.5); every case runs the same seeds, and within a case every
planner faces the same pedestrians, so each comparison is a paired difference.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

from sim_client.experiments.paper import EpisodeFn, PaperConfig, _finite, run_episode, run_paper

__all__ = ["CASES", "run_sensitivity", "write_sensitivity"]

CASES: Final[tuple[tuple[str, str, Mapping[str, Any]], ...]] = (
    ("base", "exploring prior (the rule), the paper's sensors, f = 0.5", {}),
    (
        "flat prior",
        "Gamma(1, 60 s) on every link: the service's default before the rule",
        {"prior_link_alpha": 1.0},
    ),
    (
        "heavier prior",
        "the rule at ten minutes of weight (beta = 600 s)",
        {"prior_link_beta": 600.0},
    ),
    (
        "f = 1.0",
        "every pedestrian of the three customer routes is a customer",
        {"customer_fraction": 1.0},
    ),
    (
        "waiting link counts",
        "waiting vehicles also count each outgoing link",
        {"waiting_link_counts": True},
    ),
)


def _paired(results: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    return results["comparisons"][key]["served_fraction"]  # type: ignore[no-any-return]


def _summary(results: Mapping[str, Any]) -> dict[str, Any]:
    ride = results["ride_hailing"]
    est = results["estimation"]
    cc = ride["chance_constrained"]["0.9"]
    return {
        "prior": results["config"]["prior"],
        "served": {
            "sensing": ride["sensing"]["served_fraction"]["mean"],
            "expected_value": ride["expected_value"]["served_fraction"]["mean"],
            "chance_constrained": cc["served_fraction"]["mean"],
            "oracle": ride["oracle"]["served_fraction"]["mean"],
        },
        "cc_vs_sensing": _paired(results, "chance_constrained_vs_sensing"),
        "cc_vs_expected_value": _paired(results, "chance_constrained_vs_expected_value"),
        "waiting_first_horizon": {
            "expected_value": ride["expected_value"]["waiting_first_horizon"]["mean"],
            "chance_constrained": cc["waiting_first_horizon"]["mean"],
        },
        "final_mse": {name: e["mse_mean"][-1] for name, e in est.items()},
        "estimation_comparisons": results["estimation_comparisons"],
    }


def run_sensitivity(
    base: PaperConfig,
    *,
    cases: Sequence[tuple[str, str, Mapping[str, Any]]] = CASES,
    episode_fn: EpisodeFn = run_episode,
    n_jobs: int = 1,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the estimation and ride-hailing experiments (eta 0.9) for every case.

    Parameters
    ----------
    base : PaperConfig
        Runs, seed and scenario; its experiments and etas are replaced.
    cases : sequence of (name, description, overrides)
        :class:`PaperConfig` field overrides of each case.
    episode_fn, n_jobs, progress
        As :func:`sim_client.experiments.paper.run_paper` takes them.

    Returns
    -------
    dict
        ``config`` (of the base) and ``cases``: per case its description, overrides and
        summary (prior, served fractions, paired comparisons, final errors).
    """
    out: dict[str, Any] = {}
    for name, text, overrides in cases:
        config = replace(
            base,
            experiments=("estimation", "ride_hailing"),
            etas=(0.9,),
            planners=(),
            **dict(overrides),
        )
        results = run_paper(config, episode_fn=episode_fn, n_jobs=n_jobs, progress=progress)
        out[name] = {"description": text, "overrides": dict(overrides), **_summary(results)}
    return {
        "config": {"runs": base.runs, "seed": base.seed, "scenario": base.scenario},
        "cases": out,
    }


def _f(x: Any, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def _diff(p: Mapping[str, Any]) -> str:
    if p.get("relative") is None or p.get("diff_se") is None:
        return "n/a"
    d, se = float(p["diff_mean"]), float(p["diff_se"])
    flag = "" if abs(d) > 2.0 * se else ", not resolved"
    return f"{100 * float(p['relative']):+.0f}% ({d:+.3f} ± {2 * se:.3f}{flag})"


def _se(p: Mapping[str, Any]) -> str:
    if p.get("diff_mean") is None or p.get("diff_se") is None:
        return "n/a"
    d, se = float(p["diff_mean"]), float(p["diff_se"])
    return f"{d:+.2g} ± {2 * se:.2g}" + ("" if abs(d) > 2.0 * se else " (not resolved)")


def write_sensitivity(results: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write ``sensitivity.json`` and ``sensitivity.md`` into `out_dir`.

    Parameters
    ----------
    results : mapping
        As :func:`run_sensitivity` returns.
    out_dir : path
        Created if missing.

    Returns
    -------
    list of Path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = results["config"]
    lines = [
        "# Sensitivity of the ride-hailing result",
        "",
        f"{cfg['runs']} runs per case, seed {cfg['seed']}, scenario {cfg['scenario']}; "
        "chance-constrained at eta 0.9. One setup choice changed at a time from the base "
        "case; within a case every planner faced the same pedestrians, and differences are "
        "paired by run (± 2 SE).",
        "",
        "| case | prior (links) | served: sensing / EV / CC / oracle | CC vs sensing | "
        "CC vs EV | waiting in horizon 0: EV / CC | final MSE: sensing / EV / CC / counter | "
        "final MSE, EV - sensing; CC - sensing |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, c in results["cases"].items():
        p, s, m, w = c["prior"], c["served"], c["final_mse"], c["waiting_first_horizon"]
        lines.append(
            f"| {name} | Gamma({_f(p['link_alpha'], 3)}, {_f(p['link_beta'])} s) | "
            f"{_f(s['sensing'])} / {_f(s['expected_value'])} / {_f(s['chance_constrained'])} "
            f"/ {_f(s['oracle'])} | {_diff(c['cc_vs_sensing'])} | "
            f"{_diff(c['cc_vs_expected_value'])} | {_f(w['expected_value'])} / "
            f"{_f(w['chance_constrained'])} | {_f(m['sensing'])} / {_f(m['expected_value'])} "
            f"/ {_f(m['chance_constrained'])} / {_f(m['stationary_counter'])} | "
            f"{_se(c['estimation_comparisons']['expected_value_vs_sensing'])}; "
            f"{_se(c['estimation_comparisons']['chance_constrained_vs_sensing'])} |"
        )
    lines += ["", "Cases:", ""]
    lines += [f"- **{name}**: {c['description']}." for name, c in results["cases"].items()]
    lines.append("")
    json_path = out / "sensitivity.json"
    json_path.write_text(json.dumps(_finite(dict(results)), indent=1, allow_nan=False) + "\n")
    md = out / "sensitivity.md"
    md.write_text("\n".join(lines))
    return [json_path, md]
