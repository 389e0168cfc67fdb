"""The paper's three figures, drawn from a ``results.json`` document with matplotlib (Agg).

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas, never through
pyplot, so no global backend or figure registry is touched.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["write_figures"]

_LABELS = {
    "sensing": "sensing",
    "expected_value": "expected value",
    "chance_constrained": "chance-constrained",
    "oracle": "oracle",
    "stationary_counter": "stationary counter",
}
_COLORS = {
    "sensing": "tab:gray",
    "expected_value": "tab:blue",
    "chance_constrained": "tab:red",
    "oracle": "tab:green",
    "stationary_counter": "black",
}


def _figure(rows: int) -> tuple[Figure, Any]:
    fig = Figure(figsize=(6.4, 3.6 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, 1, squeeze=False)[:, 0]


def _num(x: Any) -> float:
    return float("nan") if x is None else float(x)


def _rate_convergence(est: Mapping[str, Any], path: Path) -> Path:
    fig, (ax,) = _figure(1)
    for name in ("sensing", "expected_value", "chance_constrained", "oracle", "stationary_counter"):
        if name not in est:
            continue
        t = np.asarray(est[name]["times_s"], dtype=float) / 60.0
        y = np.asarray([_num(v) for v in est[name]["mse_mean"]])
        label = _LABELS[name]
        if name == "chance_constrained" and "eta" in est[name]:
            label += f" (eta {est[name]['eta']:g})"
        ls = "--" if name == "stationary_counter" else "-"
        ax.plot(t, y, ls, color=_COLORS[name], label=label)
    ax.set_xlabel("time (min)")
    ax.set_ylabel("MSE of customer arrival rates")
    if all(v > 0 for line in ax.get_lines() for v in np.asarray(line.get_ydata(), float)):
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("Customer arrival rate estimation error (mean over runs)")
    fig.savefig(path, dpi=120)
    return path


def _cc_eta(ride: Mapping[str, Any], path: Path) -> Path:
    fig, axes = _figure(2)
    cc = ride["chance_constrained"]
    keys = list(cc)
    x = np.arange(len(keys))
    for ax, metric, ylabel in (
        (axes[0], "served_fraction", "fraction of customers served"),
        (axes[1], "max_cost", "maximum horizon cost"),
    ):
        mean = np.asarray([_num(cc[k][metric]["mean"]) for k in keys])
        std = np.asarray([_num(cc[k][metric]["std"]) for k in keys])
        ax.errorbar(
            x,
            mean,
            yerr=std,
            fmt="o-",
            color=_COLORS["chance_constrained"],
            capsize=3,
            label=_LABELS["chance_constrained"],
        )
        for name in ("sensing", "expected_value", "oracle"):
            if name not in ride:
                continue
            m = _num(ride[name][metric]["mean"])
            s = _num(ride[name][metric]["std"])
            ax.axhline(m, color=_COLORS[name], label=_LABELS[name])
            ax.axhspan(m - s, m + s, color=_COLORS[name], alpha=0.12)
        ax.set_xticks(x, [f"eta {k}" for k in keys])
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("(a) Fraction served, higher is better (mean ± std over runs)")
    axes[1].set_title("(b) Maximum cost across horizons, lower is better")
    axes[0].legend(fontsize="small")
    fig.savefig(path, dpi=120)
    return path


def _cc_vs_ev(pc: Mapping[str, Any], path: Path) -> Path:
    fig, axes = _figure(2)
    std = np.asarray(pc["std"], dtype=float)
    for ax, metric, title in (
        (axes[0], "mean_cost", "(a) Mean cost over nodes"),
        (axes[1], "max_cost", "(b) Maximum cost over nodes"),
    ):
        for name, dx in (("expected_value", -0.05), ("chance_constrained", 0.05)):
            ax.errorbar(
                std + dx,
                pc[name][metric],
                yerr=pc[name][f"{metric}_std"],
                fmt="o-",
                color=_COLORS[name],
                capsize=3,
                label=_LABELS[name],
            )
        ax.set_xlabel("standard deviation of customer arrivals per node (5 min)")
        ax.set_ylabel("cost")
        ax.set_title(f"{title}, lower is better")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(
        f"Mean {pc['mean']:g} arrivals per node, eta {pc['eta']:g}, "
        f"{pc['n_samples']} samples (mean ± std)"
    )
    fig.savefig(path, dpi=120)
    return path


def write_figures(results: Mapping[str, Any], out_dir: Path) -> list[Path]:
    """Draw the figures of the experiments present in `results`.

    Parameters
    ----------
    results : mapping
        A ``results.json`` document.
    out_dir : Path
        Existing directory.

    Returns
    -------
    list of Path
        ``rate_convergence.png`` (estimation), ``cc_eta.png`` (ride hailing) and
        ``cc_vs_ev.png`` (planner comparison), for the experiments present.
    """
    written = []
    if "estimation" in results:
        written.append(_rate_convergence(results["estimation"], out_dir / "rate_convergence.png"))
    if "ride_hailing" in results:
        written.append(_cc_eta(results["ride_hailing"], out_dir / "cc_eta.png"))
    if "planner_comparison" in results:
        written.append(_cc_vs_ev(results["planner_comparison"], out_dir / "cc_vs_ev.png"))
    return written
