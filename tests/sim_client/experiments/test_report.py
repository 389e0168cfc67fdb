"""``report.md``: the paper named right, and verdicts that agree with their own text."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import pytest

from sim_client.experiments import PaperConfig, run_paper
from sim_client.experiments._report import PAPER_TITLE, write_report
from tests.sim_client.experiments.fakes import fake_episode, fake_episode_cc_worst

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT.parent / "shared" / "paper" / "ride-hailing-paper.tex"
EPISODES = ("estimation", "ride_hailing")


def _results(runs: int = 4, episode_fn: Any = fake_episode) -> dict[str, Any]:
    config = PaperConfig(runs=runs, seed=3, experiments=EPISODES)
    return run_paper(config, episode_fn=episode_fn)


def _claims(results: dict[str, Any], tmp_path: Path) -> dict[str, tuple[str, str]]:
    """The report's "rankings, checked" table: claim -> (here, verdict)."""
    report = write_report(results, tmp_path / "report.md").read_text()
    table = report.split("## The paper's rankings, checked")[1].split("## Differences")[0]
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    out = {}
    for row in rows[1:]:
        claim, here, verdict = (cell.strip() for cell in row.strip("|").split(" | "))
        out[claim] = (here, verdict)
    return out


def _consistent(claims: dict[str, tuple[str, str]]) -> None:
    for claim, (here, verdict) in claims.items():
        if verdict in ("**DIFFERS**", "agrees"):
            assert "not resolved" not in here, (claim, here, verdict)
        if verdict.startswith("not resolved"):
            assert "not resolved" in here, (claim, here, verdict)


def test_the_report_names_the_paper_by_its_title_and_authors(tmp_path: Path) -> None:
    report = write_report(_results(runs=2), tmp_path / "report.md").read_text()
    assert f"Miller & How, *{PAPER_TITLE}*" in report
    assert "*Ride Hailing Fleet Management*" not in report  # a section, not the title
    if PAPER.exists():
        tex = PAPER.read_text(encoding="utf-8")
        title = re.search(r"\\title\{\\LARGE \\bf ([^}]*)\}", tex)
        assert title is not None and title.group(1).strip() == PAPER_TITLE
        assert "Justin Miller and Jonathan P.\\ How" in tex


@pytest.mark.parametrize("runs", [1, 2, 4])
@pytest.mark.parametrize("episode_fn", [fake_episode, fake_episode_cc_worst])
def test_every_verdict_agrees_with_its_text(runs: int, episode_fn: Any, tmp_path: Path) -> None:
    _consistent(_claims(_results(runs, episode_fn), tmp_path))


@pytest.mark.parametrize(
    "name", ["paper", "paper-mit-tech-square", "planners/paper-campus", "planners/mit-tech-square"]
)
def test_the_committed_reports_verdicts_agree_with_their_text(name: str, tmp_path: Path) -> None:
    path = ROOT / "docs" / "experiments" / name / "results.json"
    if not path.exists():
        pytest.skip(f"{path} is not in this checkout")
    claims = _claims(json.loads(path.read_text()), tmp_path)
    _consistent(claims)
    max_cost = "chance-constrained (eta 0.9) has a lower maximum cost than expected value"
    assert claims[max_cost][1] == "**DIFFERS**"  # beyond 2 SE the other way on both networks


def test_a_single_run_resolves_nothing(tmp_path: Path) -> None:
    # Chance-constrained serves fewer than sensing in the one run, but one run has no SE.
    claims = _claims(_results(1, fake_episode_cc_worst), tmp_path)
    served = claims["chance-constrained (eta 0.9) serves more customers than sensing"]
    assert served[1] == "not resolved (opposite direction)"
    assert "one run, no SE: not resolved" in served[0]
    assert not any(verdict in ("**DIFFERS**", "agrees") for _, verdict in claims.values())
    report = (tmp_path / "report.md").read_text()
    assert "None resolved: no ranking checked above is reversed beyond 2 SE." in report


def test_no_difference_at_all_is_not_a_difference(tmp_path: Path) -> None:
    res = _results()
    zero = {"relative": 0.0, "diff_mean": 0.0, "diff_se": 0.0, "n": 4}
    res["comparisons"]["chance_constrained_vs_expected_value"]["max_cost"] = zero
    claims = _claims(res, tmp_path)
    here, verdict = claims[
        "chance-constrained (eta 0.9) has a lower maximum cost than expected value"
    ]
    assert verdict == "not resolved (no difference)"
    assert "+0 ± 0 (within 2 SE: not resolved)" in here


def _paired(d: float, se: float) -> dict[str, Any]:
    return {"relative": d, "diff_mean": d, "diff_se": se, "n": 4}


def test_another_best_eta_differs_when_it_beats_0_9_beyond_2_se(tmp_path: Path) -> None:
    res = _results()
    ride = res["ride_hailing"]["chance_constrained"]
    ride["0.7"]["served_fraction"]["mean"] = 0.9  # the best by mean
    res["comparisons"]["best_eta"] = {
        "eta": 0.7,
        "vs": {
            "0.9": _paired(0.05, 0.01),  # beyond 2 SE
            "0.5": _paired(0.01, 0.02),  # not: which must not decide the claim
            "0.1": _paired(0.2, 0.01),
        },
    }
    claims = _claims(res, tmp_path)
    here, verdict = claims["eta 0.9 serves the most customers among the chance-constrained etas"]
    assert verdict == "**DIFFERS**"
    assert here == "best eta: 0.7; 0.9 against it, -0.05 ± 0.02"
    # Within 2 SE of 0.9 it is not resolved, whatever the other etas do.
    res["comparisons"]["best_eta"]["vs"]["0.9"] = _paired(0.01, 0.01)
    here, verdict = _claims(res, tmp_path)[
        "eta 0.9 serves the most customers among the chance-constrained etas"
    ]
    assert verdict == "not resolved (opposite direction)" and "not resolved" in here


def test_a_composite_claim_differs_on_the_difference_that_is_resolved(tmp_path: Path) -> None:
    res = _results()
    est = res["estimation_comparisons"]
    est["expected_value_vs_sensing"] = _paired(0.004, 0.001)  # higher than sensing, resolved
    est["chance_constrained_vs_sensing"] = _paired(0.0001, 0.001)  # higher, within noise
    claims = _claims(res, tmp_path)
    here, verdict = claims[
        "expected value and chance-constrained end with a lower estimation error than sensing"
    ]
    assert verdict == "**DIFFERS**"
    assert here == "paired final MSE minus sensing's: expected value +0.004 ± 0.002"
    # Both lower, one within noise: not resolved, and the text names the one within noise.
    est["expected_value_vs_sensing"] = _paired(-0.004, 0.001)
    est["chance_constrained_vs_sensing"] = _paired(-0.0001, 0.001)
    here, verdict = _claims(res, tmp_path)[
        "expected value and chance-constrained end with a lower estimation error than sensing"
    ]
    assert verdict == "not resolved (same direction)"
    assert here == (
        "paired final MSE minus sensing's: chance-constrained -0.0001 ± 0.002 "
        "(within 2 SE: not resolved)"
    )


def test_the_oracle_differs_when_a_planner_beats_it_beyond_2_se(tmp_path: Path) -> None:
    res = copy.deepcopy(_results())
    res["ride_hailing"]["oracle"]["served_fraction"]["mean"] = 0.1
    res["comparisons"]["oracle_vs"]["expected_value"] = _paired(-0.3, 0.01)
    claims = _claims(res, tmp_path)
    here, verdict = claims["the oracle serves the most customers (an upper bound)"]
    assert verdict == "**DIFFERS**"
    assert "paired margin vs expected value -0.3 ± 0.02" in here


def test_the_planners_section_says_when_node_rates_learned_from_watched_time(
    tmp_path: Path,
) -> None:
    """Said for results made with it (every run since the config records it), not for the
    results made before, which lack the key."""
    results = _results(runs=2)
    assert results["config"]["node_window_rates"] is True
    said = "learn from the time shuttles watched each node"
    report = write_report(results, tmp_path / "report.md").read_text()
    assert "## Planners beyond the paper" in report and said in report
    older = copy.deepcopy(results)
    del older["config"]["node_window_rates"]
    assert said not in write_report(older, tmp_path / "older.md").read_text()
