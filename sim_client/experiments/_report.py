"""``report.md``: the reproduction's numbers side by side with the paper's, from results only.

Every statement is computed from the ``results.json`` document; where this reproduction ranks
planners differently from the paper, the report says so under "Differences from the paper".

A claim of the paper is checked by paired differences over runs (:func:`_resolution`): it
*agrees* when every difference it rests on points the paper's way beyond two standard errors,
**DIFFERS** when one points the other way beyond two standard errors, and is *not resolved*
otherwise (a difference within two standard errors, or with none: one run).  Its "here" text
shows the differences the verdict rests on (:func:`_decide`), so the two always agree.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["PAPER_TITLE", "write_report"]

PAPER_TITLE = "Demand Estimation and Chance-Constrained Fleet Management for Ride Hailing"
"""The paper's title (Justin Miller and Jonathan P. How)."""

# Chance-constrained (eta 0.9) against sensing and expected value: section Experiments,
# Ride Hailing.
PAPER_CLAIMS = {
    ("sensing", "served_fraction"): 0.73,
    ("expected_value", "served_fraction"): 0.04,
    ("sensing", "max_cost"): -0.30,
    ("expected_value", "max_cost"): -0.07,
}
_NAMES = {
    "sensing": "sensing",
    "expected_value": "expected value",
    "chance_constrained": "chance-constrained",
    "oracle": "oracle",
    "stationary_counter": "stationary counter",
    "served": "served hails",
    "pooled_expected_value": "pooled expected value",
    "pooled_served": "pooled served hails",
    "thompson": "Thompson (pooled, served hails)",
}
_PLANNER_NOTES = {
    "served": "maximises expected hails served, waiting (Erlang loss with refills) or "
    "exploring, on the paper's posteriors",
    "pooled_expected_value": "the paper's expected value on pooled-prior posteriors",
    "pooled_served": "served hails on pooled-prior posteriors",
    "thompson": "served hails on one draw from the pooled-prior posteriors",
}
# Every planner beyond the paper's also learns node rates from the time nodes were watched.
_WATCHED = (
    "Every planner beyond the paper's plans with node pedestrian rates that also learn from the "
    "time shuttles watched each node (`HAILFLEET_NODE_WINDOW_RATES`, on by default; "
    "`app.engine.watched_node_rates`)."
)


@dataclass(frozen=True)
class _Claim:
    """A claim of the paper, checked.

    Attributes
    ----------
    text : str
        The paper's claim.
    holds : bool or None
        Whether this reproduction's estimates point the paper's way; None: not measurable.
    detail : str
        What was measured: the differences the verdict rests on.
    resolved : bool
        Whether those differences are beyond two standard errors.
    tie : bool
        The deciding difference is exactly zero (neither direction).
    """

    text: str
    holds: bool | None
    detail: str
    resolved: bool = True
    tie: bool = False


def _f(x: Any, digits: int = 3) -> str:
    return "n/a" if x is None else f"{float(x):.{digits}g}"


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{100.0 * float(x):+.1f}%"


def _ms(stat: Mapping[str, Any]) -> str:
    return f"{_f(stat['mean'])} ± {_f(stat['std'])}"


def _verdict(claim: _Claim) -> str:
    """Agrees or differs only when the deciding differences are beyond 2 SE; else not
    resolved."""
    if claim.holds is not None and not claim.resolved:
        side = (
            "no difference"
            if claim.tie
            else "same direction"
            if claim.holds
            else "opposite direction"
        )
        return f"not resolved ({side})"
    return {True: "agrees", False: "**DIFFERS**", None: "not measurable"}[claim.holds]


def _resolution(p: Mapping[str, Any]) -> int | None:
    """The sign of a paired difference when it is beyond 2 SE: +1 or -1; 0 when it is not
    resolved from zero (within 2 SE, or no SE: a single run); None when there is none."""
    if p.get("diff_mean") is None:
        return None
    d = float(p["diff_mean"])
    if p.get("diff_se") is None:
        return 0
    if abs(d) > 2.0 * float(p["diff_se"]):
        return 1 if d > 0.0 else -1
    return 0


def _noise(p: Mapping[str, Any]) -> str:
    """A paired difference ± 2 SE, tagged when it is not resolved from zero."""
    if p.get("diff_mean") is None:
        return "n/a"
    d = float(p["diff_mean"])
    if p.get("diff_se") is None:
        return f"{d:+.3g} (one run, no SE: not resolved)"
    se = float(p["diff_se"])
    tag = "" if _resolution(p) else " (within 2 SE: not resolved)"
    return (f"{d:+.3g} ± {2.0 * se:.2g}" if se > 1e-12 * abs(d) else f"{d:+.3g} ± 0") + tag


def _decide(
    parts: Sequence[tuple[str, Mapping[str, Any]]], want: int
) -> tuple[bool | None, bool, bool, list[tuple[str, Mapping[str, Any]]]]:
    """Check a claim that every paired difference of `parts` has sign `want` (+1 or -1).

    Returns
    -------
    holds, resolved, tie : bool or None, bool, bool
        Whether every difference points `want`'s way (None: a difference is missing);
        whether that is beyond 2 SE (all of them when it holds, one when it does not); and
        whether the deciding differences are exactly zero.
    deciding : list of (label, paired)
        The differences the verdict rests on: when it holds and is resolved, every one; when
        it holds but is not resolved, those within 2 SE; when it does not hold, those beyond
        2 SE the other way, or if none, those pointing the other way (all within 2 SE).
    """
    if not parts or any(p.get("diff_mean") is None for _, p in parts):
        return None, True, False, []
    toward = [(label, p) for label, p in parts if want * float(p["diff_mean"]) > 0.0]
    if len(toward) == len(parts):
        unresolved = [(label, p) for label, p in parts if _resolution(p) != want]
        return True, not unresolved, False, unresolved or list(parts)
    reversed_ = [(label, p) for label, p in parts if _resolution(p) == -want]
    if reversed_:
        return False, True, False, reversed_
    against = [(label, p) for label, p in parts if want * float(p["diff_mean"]) <= 0.0]
    tie = all(float(p["diff_mean"]) == 0.0 for _, p in against)
    return False, False, tie, against


def _labelled(parts: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    return "; ".join(f"{label} {_noise(p)}" if label else _noise(p) for label, p in parts)


def _ride_hailing(results: Mapping[str, Any], lines: list[str], claims: list[_Claim]) -> None:
    ride = results["ride_hailing"]
    comp = results["comparisons"]
    eta = comp["eta"]
    lines += [
        "## Ride hailing (figure cc_eta.png)",
        "",
        f"Mean ± std over {results['config']['runs']} runs; every planner faced the same "
        "pedestrians in each run.",
        "",
        "| planner | fraction served | maximum horizon cost |",
        "| --- | --- | --- |",
    ]
    for name in ("sensing", "expected_value", "oracle"):
        r = ride[name]
        lines.append(f"| {_NAMES[name]} | {_ms(r['served_fraction'])} | {_ms(r['max_cost'])} |")
    for key, r in ride["chance_constrained"].items():
        lines.append(
            f"| chance-constrained, eta {key} | {_ms(r['served_fraction'])} | "
            f"{_ms(r['max_cost'])} |"
        )
    if "waiting_vehicles" in ride["sensing"]:
        lines += [
            "",
            "Diagnostics of the plans (mean ± std over runs): vehicles the plan kept waiting "
            "per horizon, the same in the first horizon, and the share of them waiting at an "
            "origin of a customer-carrying route; at the hour's end, the share of customer "
            "origins none of whose outgoing links any vehicle drove, and the share never "
            "observed at the node (no pickup, no non-customer counted).",
            "",
            "| planner | waiting vehicles per horizon | in the first horizon | "
            "share at customer origins | customer origins undriven | unwatched |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        rows = [(_NAMES[n], ride[n]) for n in ("sensing", "expected_value", "oracle")]
        rows += [(f"chance-constrained, eta {k}", r) for k, r in ride["chance_constrained"].items()]
        none = {"mean": None, "std": None}
        for name, r in rows:
            lines.append(
                f"| {name} | {_ms(r['waiting_vehicles'])} | "
                f"{_ms(r.get('waiting_first_horizon', {'mean': None, 'std': None}))} | "
                f"{_ms(r['waiting_at_customer_origins'])} | "
                f"{_ms(r.get('customer_origins_undriven', none))} | "
                f"{_ms(r.get('customer_origins_unwatched', none))} |"
            )
    lines += [
        "",
        f"### Chance-constrained at eta {eta:g} against the paper",
        "",
        "Relative change of the mean; the paired difference (same runs) is shown ± 2 standard "
        "errors.",
        "",
        "| comparison | paper | this reproduction | paired difference | verdict |",
        "| --- | --- | --- | --- | --- |",
    ]
    for (other, metric), paper in PAPER_CLAIMS.items():
        p = comp[f"chance_constrained_vs_{other}"][metric]
        rel = p["relative"]
        holds, resolved, tie, _ = _decide([("", p)], 1 if paper > 0.0 else -1)
        what = "served" if metric == "served_fraction" else "max cost"
        text = f"{what} vs {_NAMES[other]}"
        verb = "serves more customers" if paper > 0 else "has a lower maximum cost"
        claim = _Claim(
            f"chance-constrained (eta {eta:g}) {verb} than {_NAMES[other]}",
            holds,
            f"{_pct(rel)} (paper {_pct(paper)})"
            + ("" if resolved or holds is None else f"; {_noise(p)}"),
            resolved=resolved,
            tie=tie,
        )
        claims.append(claim)
        lines.append(f"| {text} | {_pct(paper)} | {_pct(rel)} | {_noise(p)} | {_verdict(claim)} |")
    lines.append("")

    cc = ride["chance_constrained"]
    served = {k: v["served_fraction"]["mean"] for k, v in cc.items()}
    if all(v is not None for v in served.values()) and len(served) > 1:
        best = max(served, key=lambda k: float(served[k]))
        paired = comp.get("best_eta", {}).get("vs", {})
        claims.append(_best_eta(best, served, paired))
    oracle = ride["oracle"]["served_fraction"]["mean"]
    others = [ride[n]["served_fraction"]["mean"] for n in ("sensing", "expected_value")]
    others += list(served.values())
    if oracle is not None and all(v is not None for v in others):
        top = max(float(v) for v in others)
        paired = comp.get("oracle_vs", {})
        text = "the oracle serves the most customers (an upper bound)"
        summary = f"oracle {_f(oracle)}, best other {_f(top)}"
        if not paired:
            claims.append(
                _Claim(
                    text,
                    float(oracle) >= top,
                    summary + "; no paired comparison: not resolved",
                    resolved=False,
                )
            )
        else:
            parts = [(f"vs {_eta_label(k)}", p) for k, p in paired.items()]
            holds, resolved, tie, deciding = _decide(parts, 1)
            if holds and resolved:
                # Every margin is beyond 2 SE: the smallest says enough.
                weakest = min(deciding, key=lambda lp: float(lp[1]["diff_mean"]))
                detail = f"{summary}; smallest paired margin {_noise(weakest[1])}"
            else:
                detail = f"{summary}; paired margin {_labelled(deciding)}"
            claims.append(_Claim(text, holds, detail, resolved=resolved, tie=tie))


def _eta_label(key: str) -> str:
    """``oracle_vs`` keys as planners: ``chance_constrained_0.9`` is chance-constrained 0.9."""
    if key.startswith("chance_constrained_"):
        return f"chance-constrained {key.removeprefix('chance_constrained_')}"
    return _NAMES.get(key, key)


def _best_eta(
    best: str, served: Mapping[str, Any], paired: Mapping[str, Mapping[str, Any]]
) -> _Claim:
    """The paper's best eta, 0.9, against the best by mean, `best`, paired by run."""
    text = "eta 0.9 serves the most customers among the chance-constrained etas"
    if "0.9" not in served:
        return _Claim(text, None, f"best eta: {best}; eta 0.9 was not run")
    if not paired:
        return _Claim(
            text,
            best == "0.9",
            f"best eta: {best}; no paired comparison: not resolved",
            resolved=False,
        )
    if best == "0.9":
        # It holds beyond 2 SE when 0.9 serves more than every other eta beyond 2 SE.
        holds, resolved, tie, deciding = _decide([(f"eta {k}", p) for k, p in paired.items()], 1)
        if holds and resolved:
            weakest = min(deciding, key=lambda lp: float(lp[1]["diff_mean"]))
            detail = f"best eta: 0.9; against the next best ({weakest[0]}), {_noise(weakest[1])}"
        else:
            detail = f"best eta: 0.9; against {_labelled(deciding)}"
        return _Claim(text, holds, detail, resolved=resolved, tie=tie)
    # Another eta serves the most: the claim fails beyond 2 SE when it beats 0.9 beyond 2 SE.
    p = paired.get("0.9", {})
    return _Claim(
        text,
        False,
        f"best eta: {best}; 0.9 against it, {_noise(_negated(p))}",
        resolved=_resolution(p) == 1,
        tie=p.get("diff_mean") == 0.0,
    )


def _negated(p: Mapping[str, Any]) -> dict[str, Any]:
    """A paired difference the other way round (b - a for a - b)."""
    d = p.get("diff_mean")
    return {**p, "diff_mean": None if d is None else -float(d)}


def _planners(results: Mapping[str, Any], lines: list[str]) -> None:
    """Every planner against expected value and chance-constrained, paired, and a default."""
    ride = results["ride_hailing"]
    comp = results["comparisons"]
    eta = comp["eta"]
    table = comp.get("planners", {})
    ours = [p for p in results["config"].get("planners", []) if p in ride]
    if not table:
        return
    lines += [
        "## Planners beyond the paper",
        "",
        "".join(f"- `{p}`: {_PLANNER_NOTES.get(p, p)}.\n" for p in ours)
        + (f"\n{_WATCHED}\n" if results["config"].get("node_window_rates") else ""),
        f"Served fraction, and its paired difference (same runs) against expected value and "
        f"chance-constrained (eta {eta:g}) ± 2 SE; maximum horizon cost; vehicle-minutes of "
        "the fleet under wait orders and under exploration routes in the hour (mean ± std).",
        "",
        f"| planner | served | vs expected value | vs chance-constrained {eta:g} | "
        "max horizon cost | vehicle-min waiting | vehicle-min exploring |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    none = {"mean": None, "std": None}
    rows: list[tuple[str, Mapping[str, Any], Mapping[str, Any]]] = [
        (_NAMES.get(p, p), ride[p], table[p]) for p in ("sensing", "expected_value")
    ]
    cc_row = {
        "vs_expected_value": comp["chance_constrained_vs_expected_value"]["served_fraction"],
        "vs_chance_constrained": None,
    }
    rows.append(
        (f"chance-constrained, eta {eta:g}", ride["chance_constrained"][f"{eta:g}"], cc_row)
    )
    rows += [(_NAMES.get(p, p), ride[p], table[p]) for p in ("oracle", *ours)]
    for name, r, paired in rows:
        vs_ev, vs_cc = (
            "reference"
            if paired[key] is None or (name, key) == (_NAMES["expected_value"], "vs_expected_value")
            else f"{_pct(paired[key]['relative'])}, {_noise(paired[key])}"
            for key in ("vs_expected_value", "vs_chance_constrained")
        )
        lines.append(
            f"| {name} | {_ms(r['served_fraction'])} | {vs_ev} | {vs_cc} | "
            f"{_ms(r['max_cost'])} | {_ms(r.get('waiting_vehicle_min', none))} | "
            f"{_ms(r.get('exploring_vehicle_min', none))} |"
        )
    winners = [
        p
        for p in ours
        if _resolution(table[p]["vs_expected_value"]) == 1
        and _resolution(table[p]["vs_chance_constrained"]) == 1
    ]
    lines.append("")
    if winners:
        best = max(winners, key=lambda p: float(ride[p]["served_fraction"]["mean"]))
        others = [p for p in winners if p != best]
        lines.append(
            f"On this network `{best}` serves the most hails of the planners that serve more "
            f"than both expected value and chance-constrained (eta {eta:g}) beyond 2 SE"
            + (f" (also above both: {', '.join(f'`{p}`' for p in others)})" if others else "")
            + "; the oracle needs the future and is no candidate. By this run it is the "
            "planner a service on this network should default to."
        )
    else:
        lines.append(
            "No planner beyond the paper serves more than both expected value and "
            f"chance-constrained (eta {eta:g}) beyond 2 SE on this network."
        )
    lines.append("")


def _at(times: Sequence[float], values: Sequence[Any], t: float) -> Any:
    best = min(range(len(times)), key=lambda i: abs(float(times[i]) - t))
    return values[best]


def _estimation(results: Mapping[str, Any], lines: list[str], claims: list[_Claim]) -> None:
    est = results["estimation"]
    lines += [
        "## Estimation (figure rate_convergence.png)",
        "",
        "Mean squared error between true and estimated customer arrival rates, mean over runs.",
        "",
        "| strategy | MSE at 10 min | MSE at end |",
        "| --- | --- | --- |",
    ]
    final: dict[str, float | None] = {}
    for name, e in est.items():
        times, mse = e["times_s"], e["mse_mean"]
        if not times:
            final[name] = None
            lines.append(f"| {_NAMES[name]} | n/a | n/a |")
            continue
        final[name] = mse[-1]
        lines.append(f"| {_NAMES[name]} | {_f(_at(times, mse, 600.0))} | {_f(mse[-1])} |")
    lines.append("")

    def value(name: str) -> float | None:
        v = final.get(name)
        return None if v is None else float(v)

    s, ev, cc, st = (
        value(n) for n in ("sensing", "expected_value", "chance_constrained", "stationary_counter")
    )
    paired = results.get("estimation_comparisons")
    if paired is not None:
        _paired_estimation(paired, lines, claims)
    elif None not in (s, ev, cc):
        assert s is not None and ev is not None and cc is not None
        claims.append(
            _Claim(
                "sensing ends with a higher estimation error than expected value and "
                "chance-constrained",
                s > ev and s > cc,
                f"final MSE sensing {_f(s)}, expected value {_f(ev)}, chance-constrained {_f(cc)}"
                "; no paired comparison: not resolved",
                resolved=False,
            )
        )
    planners = [value(n) for n in ("sensing", "expected_value", "chance_constrained", "oracle")]
    if paired is None and st is not None and all(v is not None for v in planners):
        low = min(float(v) for v in planners if v is not None)
        claims.append(
            _Claim(
                "the stationary counter has the lowest final estimation error",
                st <= low,
                f"stationary counter {_f(st)}, best planner {_f(low)}; no paired comparison: "
                "not resolved",
                resolved=False,
            )
        )


def _paired_estimation(paired: Mapping[str, Any], lines: list[str], claims: list[_Claim]) -> None:
    """The estimation claims from final errors paired by run (negative: lower error)."""
    lines += [
        "Final error, paired by run (difference ± 2 SE; negative: the first is lower).",
        "",
        "| comparison | paired difference of the final MSE |",
        "| --- | --- |",
    ]
    for key, p in paired.items():
        first, second = key.split("_vs_")
        lines.append(f"| {_NAMES[first]} - {_NAMES[second]} | {_noise(p)} |")
    lines.append("")

    def lower(keys: Sequence[str], label: int) -> tuple[bool | None, bool, bool, str]:
        """Every difference of `keys` negative; each labelled by its `label`-th planner."""
        if not keys or any(k not in paired for k in keys):
            return None, True, False, "n/a"
        parts = [(_NAMES[k.split("_vs_")[label]], paired[k]) for k in keys]
        holds, resolved, tie, deciding = _decide(parts, -1)
        return holds, resolved, tie, _labelled(deciding) if deciding else "n/a"

    keys = ["expected_value_vs_sensing", "chance_constrained_vs_sensing"]
    holds, resolved, tie, detail = lower(keys, 0)
    claims.append(
        _Claim(
            "expected value and chance-constrained end with a lower estimation error than sensing",
            holds,
            f"paired final MSE minus sensing's: {detail}",
            resolved=resolved,
            tie=tie,
        )
    )
    keys = [k for k in paired if k.startswith("stationary_counter_vs_")]
    holds, resolved, tie, detail = lower(keys, 1)
    claims.append(
        _Claim(
            "the stationary counter has the lowest final estimation error",
            holds,
            f"paired final MSE, the counter's minus: {detail}",
            resolved=resolved,
            tie=tie,
        )
    )


def _planner_comparison(results: Mapping[str, Any], lines: list[str], claims: list[_Claim]) -> None:
    pc = results["planner_comparison"]
    ev, cc = pc["expected_value"], pc["chance_constrained"]
    lines += [
        "## Planner comparison (figure cc_vs_ev.png)",
        "",
        f"{pc['n_nodes']} nodes, negative-binomial arrivals with mean {pc['mean']:g} per node "
        f"per 5-minute horizon (1 ped/min), no fleet limit, eta {pc['eta']:g}, "
        f"{pc['n_samples']} sampled arrival vectors per standard deviation (mean ± std over "
        "samples). Node cost C_n = (c_n - v_n)^2.",
        "",
        "| std | vehicles/node EV | vehicles/node CC | mean cost EV | mean cost CC | "
        "max cost EV | max cost CC |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    n = len(pc["std"])
    for i in range(n):
        lines.append(
            f"| {pc['std'][i]:.3g} | {ev['vehicles_per_node'][i]} | "
            f"{cc['vehicles_per_node'][i]} | {_f(ev['mean_cost'][i])} ± "
            f"{_f(ev['mean_cost_std'][i])} | {_f(cc['mean_cost'][i])} ± "
            f"{_f(cc['mean_cost_std'][i])} | {_f(ev['max_cost'][i])} ± "
            f"{_f(ev['max_cost_std'][i])} | {_f(cc['max_cost'][i])} ± "
            f"{_f(cc['max_cost_std'][i])} |"
        )
    lines.append("")
    differ = [i for i in range(n) if ev["vehicles_per_node"][i] != cc["vehicles_per_node"][i]]
    mean_ok = all(ev["mean_cost"][i] <= cc["mean_cost"][i] for i in differ)
    max_ok = all(cc["max_cost"][i] <= ev["max_cost"][i] for i in differ)
    same = n - len(differ)
    note = f" ({same} std value(s) where both plans coincide are excluded)" if same else ""
    claims.append(
        _Claim(
            "expected value has the lower mean cost",
            mean_ok if differ else None,
            f"holds at {sum(ev['mean_cost'][i] <= cc['mean_cost'][i] for i in differ)} of "
            f"{len(differ)} std values{note}",
        )
    )
    claims.append(
        _Claim(
            "chance-constrained has the lower maximum cost",
            max_ok if differ else None,
            f"holds at {sum(cc['max_cost'][i] <= ev['max_cost'][i] for i in differ)} of "
            f"{len(differ)} std values{note}",
        )
    )


def _where_vehicles_waited(results: Mapping[str, Any]) -> list[str]:
    """Facts from the plan diagnostics that bear on a ride-hailing difference."""
    ride = results.get("ride_hailing")
    if not ride or "waiting_vehicles" not in ride["sensing"]:
        return []
    eta = results["comparisons"]["eta"]
    rows = [
        (f"chance-constrained (eta {eta:g})", ride["chance_constrained"][f"{eta:g}"]),
        ("expected value", ride["expected_value"]),
        ("oracle", ride["oracle"]),
    ]
    first = {name: r.get("waiting_first_horizon", {"mean": None})["mean"] for name, r in rows}
    parts = [
        f"{name} kept {_f(r['waiting_vehicles']['mean'])} vehicles waiting per horizon "
        f"({_f(first[name])} in the first), "
        f"{_pct(r['waiting_at_customer_origins']['mean']).lstrip('+')} of them at customer "
        "origins"
        for name, r in rows
    ]
    return [
        "",
        "Where the plans put vehicles (from the diagnostics above): " + "; ".join(parts) + ". "
        "A vehicle kept waiting away from the customer origins serves no customer there and "
        "drives no link: it learns only about the node it waits at. (The paper has the "
        "expected-value and chance-constrained planners send every vehicle exploring at "
        "first, waiting only after about 10 minutes.)",
    ]


def _prior_lines(cfg: Mapping[str, Any]) -> list[str]:
    prior = cfg.get("prior")
    if not prior:
        return []
    how = (
        "derived by `app.engine.exploring_prior` (weight one minute of observation, uniform "
        "fractions, the largest mean that leaves the first expected-value and "
        f"chance-constrained (eta {cfg['estimation_eta']:g}) plans empty)"
        if cfg.get("prior_rule") == "exploring"
        else "given"
    )
    rate = 60.0 * float(prior["link_alpha"]) / float(prior["link_beta"])
    sweep = (
        " Every eta of the ride-hailing sweep plans with this one prior, so that its runs differ "
        "in eta only; a service at another eta derives its own (at eta 0.99 a smaller one: "
        "under this prior chance-constrained at 0.99 keeps vehicles waiting from horizon 0)."
        if cfg.get("prior_rule") == "exploring"
        else ""
    )
    return [
        f"Prior, the same for every planner and for the stationary counter ({how}): links "
        f"Gamma({_f(prior['link_alpha'], 4)}, {_f(prior['link_beta'], 4)} s), a mean of "
        f"{_f(rate, 3)} pedestrians/min; node fractions "
        f"Beta({_f(prior['fraction_a'])}, {_f(prior['fraction_b'])}). Customer fraction of "
        f"the customer routes: {_f(cfg.get('customer_fraction', 0.5))}.{sweep}",
        "",
    ]


def write_report(
    results: Mapping[str, Any],
    path: Path,
    *,
    figures: Sequence[str] = (),
    notes: str | None = None,
) -> Path:
    """Write ``report.md`` for a ``results.json`` document.

    Parameters
    ----------
    results : mapping
        As :func:`sim_client.experiments.paper.run_paper` returns (NaN already replaced by
        ``None``).
    path : Path
        File to write.
    figures : sequence of str, optional
        Figure file names (relative to the report) to embed.
    notes : str, optional
        Markdown appended under "Investigation": what a person found looking into the
        results (the numbers above stay generated).

    Returns
    -------
    Path
        `path`.
    """
    cfg = results["config"]
    routes = (
        "ten routes drawn afresh for every run"
        if cfg["scenario_seed"] is None
        else f"routes of seed {cfg['scenario_seed']} in every run"
    )
    lines = [
        "# Reproduction of the paper's experiments",
        "",
        f"Miller & How, *{PAPER_TITLE}*: section Experiments, and the Planner Comparison of "
        "section Ride Hailing Fleet Management. Generated by `hailfleet-sim experiment paper` "
        "from `results.json`.",
        "",
        f"Configuration: experiments {', '.join(cfg['experiments'])}; runs {cfg['runs']}; "
        f"seed {cfg['seed']}; scenario {cfg['scenario']} ({routes}); "
        f"planner-comparison samples {cfg['samples']}. Standard deviations are population "
        "standard deviations (ddof 0).",
        "",
        *_prior_lines(cfg),
        "Sensors: "
        + (
            "the paper's, plus the what-if `--waiting-link-counts` (a waiting vehicle also "
            "reports how many pedestrians entered each outgoing link of its node while it "
            "watched)."
            if cfg.get("waiting_link_counts")
            else "the paper's (moving-observer link counts; non-customers seen at nodes; pickups)."
        ),
        "",
    ]
    claims: list[_Claim] = []
    if "ride_hailing" in results:
        _ride_hailing(results, lines, claims)
        _planners(results, lines)
    if "estimation" in results:
        _estimation(results, lines, claims)
    if "planner_comparison" in results:
        _planner_comparison(results, lines, claims)
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({f})" for f in figures] + [""]
    lines += ["## The paper's rankings, checked", "", "| paper's claim | here | verdict |"]
    lines.append("| --- | --- | --- |")
    lines += [f"| {c.text} | {c.detail} | {_verdict(c)} |" for c in claims]
    lines += ["", "## Differences from the paper", ""]
    differ = [c for c in claims if c.holds is False and c.resolved]
    unresolved = [c for c in claims if c.holds is not None and not c.resolved]
    if differ:
        lines.append(
            "This reproduction does NOT rank the planners as the paper does on the following "
            "points (each a paired difference beyond 2 SE the other way, or in the planner "
            "comparison a mean cost at a standard deviation where the two plans differ). "
            "Nothing was tuned toward the paper's answer; these are the measured results."
        )
        lines.append("")
        lines += [f"- Paper: {c.text}. Here: {c.detail}." for c in differ]
    else:
        lines.append("None resolved: no ranking checked above is reversed beyond 2 SE.")
    if unresolved:
        lines += [
            "",
            "Not resolved at this number of runs (a paired difference within 2 SE, or from "
            "a single run):",
            "",
        ]
        lines += [f"- Paper: {c.text}. Here: {c.detail}." for c in unresolved]
    if differ or unresolved:
        lines += _where_vehicles_waited(results)
    lines.append("")
    if notes:
        lines += ["## Investigation", "", notes.strip(), ""]
    path.write_text("\n".join(lines))
    return path
