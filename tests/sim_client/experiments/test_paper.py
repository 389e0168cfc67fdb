"""The experiment runner: seeds, schema, determinism, aggregation, figures and report."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim_client.experiments import (
    ETAS,
    EXPERIMENTS,
    OUR_PLANNERS,
    EpisodeSpec,
    PaperConfig,
    episode_specs,
    run_paper,
    write_outputs,
)
from tests.sim_client.experiments.fakes import TIMES, fake_episode, fake_episode_cc_worst

EPISODES = ("estimation", "ride_hailing")
SMALL = {"samples": 30, "stds": (5.0**0.5, 4.0)}


def _run(seed: int = 3, runs: int = 4, **kwargs: Any) -> dict[str, Any]:
    config = PaperConfig(runs=runs, seed=seed, **SMALL)
    return run_paper(config, episode_fn=kwargs.pop("episode_fn", fake_episode), **kwargs)


def test_planners_of_a_run_share_the_world_seed() -> None:
    specs = episode_specs(PaperConfig(runs=3))
    # 3 baselines + 6 etas + our 4 for ride hailing; estimation's four are among them.
    assert len(specs) == 13 * 3
    by_run: dict[int, set[tuple[int, ...]]] = {}
    planner_seeds: dict[int, set[int]] = {}
    for s in specs:
        by_run.setdefault(s.run, set()).add(tuple(s.seed_sequence().generate_state(4)))
        planner_seeds.setdefault(s.run, set()).add(s.planner_seed)
    assert all(len(seeds) == 1 for seeds in by_run.values())
    assert len({next(iter(v)) for v in by_run.values()}) == 3
    assert all(len(seeds) == 1 for seeds in planner_seeds.values())
    assert len({next(iter(v)) for v in planner_seeds.values()}) == 3
    kinds = {(s.planner, s.eta) for s in specs}
    assert kinds == {("sensing", None), ("expected_value", None), ("oracle", None)} | {
        ("chance_constrained", e) for e in ETAS
    } | {(p, None) for p in OUR_PLANNERS}
    assert OUR_PLANNERS == ("served", "pooled_expected_value", "pooled_served", "thompson")
    assert len(episode_specs(PaperConfig(runs=3, planners=()))) == 9 * 3


def test_routes_are_drawn_per_run_unless_fixed() -> None:
    specs = episode_specs(PaperConfig(runs=4, seed=2))
    per_run = {s.run: s.scenario_seed for s in specs}
    assert all(s.scenario_seed == per_run[s.run] for s in specs)
    assert len(set(per_run.values())) == 4
    fixed = episode_specs(PaperConfig(runs=4, seed=2, scenario_seed=9))
    assert {s.scenario_seed for s in fixed} == {9}
    assert [s.seed_sequence().generate_state(2).tolist() for s in fixed] == [
        s.seed_sequence().generate_state(2).tolist() for s in specs
    ]


def test_planners_of_a_run_face_the_same_world_in_one_process() -> None:
    # The fake spawns from its generator like the world does; served fractions of one run
    # differ between planners by constants only, so the paired difference has no spread.
    res = run_paper(PaperConfig(runs=4, experiments=("ride_hailing",)), episode_fn=fake_episode)
    paired = res["comparisons"]["chance_constrained_vs_expected_value"]["served_fraction"]
    assert paired["diff_mean"] == pytest.approx(0.02)
    assert paired["diff_se"] < 1e-12


def test_more_runs_keep_the_earlier_runs_seeds() -> None:
    few = {
        (s.planner, s.eta, s.run): s.seed_sequence().generate_state(4).tolist()
        for s in episode_specs(PaperConfig(runs=2, seed=5))
    }
    many = {
        (s.planner, s.eta, s.run): s.seed_sequence().generate_state(4).tolist()
        for s in episode_specs(PaperConfig(runs=5, seed=5))
    }
    assert all(many[k] == v for k, v in few.items())


def test_estimation_only_needs_four_planners() -> None:
    specs = episode_specs(PaperConfig(runs=2, experiments=("estimation",)))
    assert [(s.planner, s.eta) for s in specs[::2]] == [
        ("sensing", None),
        ("expected_value", None),
        ("chance_constrained", 0.9),
        ("oracle", None),
    ]
    assert episode_specs(PaperConfig(runs=2, experiments=("planner_comparison",))) == []


def test_results_schema() -> None:
    res = _run()
    assert set(res) == {
        "config",
        "ride_hailing",
        "comparisons",
        "estimation",
        "estimation_comparisons",
        "planner_comparison",
    }
    assert res["config"]["runs"] == 4 and res["config"]["seed"] == 3
    assert res["config"]["scenario"] == "paper-campus"
    ride = res["ride_hailing"]
    for planner in ("sensing", "expected_value", "oracle"):
        for metric in ("served_fraction", "max_cost"):
            assert {"mean", "std"} <= set(ride[planner][metric])
    assert list(ride["chance_constrained"]) == ["0.1", "0.3", "0.5", "0.7", "0.9", "0.99"]
    for entry in ride["chance_constrained"].values():
        assert {"mean", "std"} <= set(entry["served_fraction"]) & set(entry["max_cost"])
    est = res["estimation"]
    assert set(est) == {
        "sensing",
        "expected_value",
        "chance_constrained",
        "oracle",
        "stationary_counter",
    }
    for entry in est.values():
        assert entry["times_s"] == TIMES
        assert len(entry["mse_mean"]) == len(TIMES)
    pc = res["planner_comparison"]
    assert pc["std"] == list(SMALL["stds"])
    for planner in ("expected_value", "chance_constrained"):
        assert len(pc[planner]["mean_cost"]) == len(pc[planner]["max_cost"]) == 2
    json.dumps(res, allow_nan=False)


def test_same_seed_same_results_and_another_seed_differs() -> None:
    assert _run(seed=3) == _run(seed=3)
    assert _run(seed=3)["ride_hailing"] != _run(seed=4)["ride_hailing"]


def test_process_pool_gives_the_same_results() -> None:
    assert _run(runs=3, n_jobs=2) == _run(runs=3, n_jobs=1)


def test_aggregates_are_the_episode_statistics() -> None:
    config = PaperConfig(runs=5, seed=11, experiments=EPISODES)
    res = run_paper(config, episode_fn=fake_episode)
    specs = episode_specs(config)

    def values(planner: str, eta: float | None, key: str) -> list[Any]:
        return [fake_episode(s)[key] for s in specs if (s.planner, s.eta) == (planner, eta)]

    served = values("sensing", None, "served_fraction")
    assert res["ride_hailing"]["sensing"]["served_fraction"]["mean"] == pytest.approx(
        np.mean(served)
    )
    assert res["ride_hailing"]["sensing"]["served_fraction"]["std"] == pytest.approx(np.std(served))
    cost = values("chance_constrained", 0.3, "max_cost")
    assert res["ride_hailing"]["chance_constrained"]["0.3"]["max_cost"]["mean"] == pytest.approx(
        np.mean(cost)
    )
    mse = np.mean(values("oracle", None, "mse"), axis=0)
    assert res["estimation"]["oracle"]["mse_mean"] == pytest.approx(mse.tolist())
    stationary = [
        fake_episode(s)["stationary_mse"]
        for s in specs
        if (s.planner, s.eta)
        in {
            ("sensing", None),
            ("expected_value", None),
            ("chance_constrained", 0.9),
            ("oracle", None),
        }
    ]
    assert res["estimation"]["stationary_counter"]["mse_mean"] == pytest.approx(
        np.mean(stationary, axis=0).tolist()
    )
    cc = np.asarray(values("chance_constrained", 0.9, "served_fraction"))
    sensing = np.asarray(served)
    paired = res["comparisons"]["chance_constrained_vs_sensing"]["served_fraction"]
    assert paired["relative"] == pytest.approx(cc.mean() / sensing.mean() - 1)
    assert paired["diff_mean"] == pytest.approx((cc - sensing).mean())
    assert paired["diff_se"] == pytest.approx((cc - sensing).std(ddof=1) / np.sqrt(5))


def _no_diagnostics(spec: EpisodeSpec) -> dict[str, Any]:
    out = fake_episode(spec)
    for key in (
        "waiting_vehicles",
        "waiting_first_horizon",
        "waiting_at_customer_origins",
        "waiting_vehicle_min",
        "exploring_vehicle_min",
    ):
        del out[key]
    return out


def test_diagnostics_are_optional_and_skip_nan() -> None:
    config = PaperConfig(runs=3, experiments=("ride_hailing",))
    ride = run_paper(config, episode_fn=fake_episode)["ride_hailing"]
    assert ride["oracle"]["waiting_vehicles"] == {
        "mean": 3.0,
        "std": 0.0,
        "n": 3,
        "runs": [3.0, 3.0, 3.0],
    }
    nan = ride["sensing"]["waiting_at_customer_origins"]
    assert (nan["mean"], nan["std"], nan["n"]) == (None, None, 0)
    assert nan["runs"] == [None, None, None]


def test_every_planner_keeps_its_runs_in_run_order_and_is_paired() -> None:
    config = PaperConfig(runs=5, seed=4, experiments=("ride_hailing",), etas=(0.5, 0.9))
    specs = episode_specs(config)
    res = run_paper(config, episode_fn=fake_episode)
    ride, planners = res["ride_hailing"], res["comparisons"]["planners"]
    for p in ("sensing", "expected_value", "oracle", *OUR_PLANNERS):
        want = [fake_episode(s)["served_fraction"] for s in specs if s.planner == p]
        assert ride[p]["served_fraction"]["runs"] == want
        ev = ride["expected_value"]["served_fraction"]["runs"]
        cc = ride["chance_constrained"]["0.9"]["served_fraction"]["runs"]
        for key, ref in (("vs_expected_value", ev), ("vs_chance_constrained", cc)):
            d = np.subtract(want, ref)
            got = planners[p][key]
            assert got["diff_mean"] == pytest.approx(d.mean())
            assert got["diff_se"] == pytest.approx(d.std(ddof=1) / math.sqrt(5))
    cc9 = [fake_episode(s)["served_fraction"] for s in specs if s.eta == 0.9]
    assert ride["chance_constrained"]["0.9"]["served_fraction"]["runs"] == cc9
    assert "chance_constrained" not in planners
    bare = run_paper(config, episode_fn=_no_diagnostics)["ride_hailing"]
    assert set(bare["oracle"]) == {"served_fraction", "max_cost"}


def _bad_grid(spec: EpisodeSpec) -> dict[str, Any]:
    out = fake_episode(spec)
    if spec.run == 1:
        out["mse_times_s"] = out["mse_times_s"][:-1]
    return out


def _missing_key(spec: EpisodeSpec) -> dict[str, Any]:
    out = fake_episode(spec)
    del out["max_cost"]
    return out


def test_malformed_episodes_are_rejected() -> None:
    config = PaperConfig(runs=2, experiments=EPISODES)
    with pytest.raises(ValueError, match="mse_times_s"):
        run_paper(config, episode_fn=_bad_grid)
    with pytest.raises(ValueError, match="max_cost"):
        run_paper(config, episode_fn=_missing_key)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"runs": 0}, "runs"),
        ({"seed": -1}, "seed"),
        ({"experiments": ("bogus",)}, "experiments"),
        ({"experiments": ()}, "experiments"),
        ({"etas": (0.9, 1.0)}, "etas"),
        ({"samples": 0}, "samples"),
        ({"scenario": "mars"}, "scenario"),
        ({"customer_fraction": 0.0}, "customer_fraction"),
        ({"prior_link_alpha": -1.0}, "prior_link_alpha"),
        ({"prior_link_beta": float("inf")}, "prior_link_beta"),
    ],
)
def test_bad_config_is_named(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PaperConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_jobs": 0}, "n_jobs"),
        ({"backend": "threads"}, "backend"),
        ({"backend": "dask"}, "scheduler"),
        ({"scheduler": "tcp://127.0.0.1:1"}, "scheduler"),
    ],
)
def test_bad_parallelism_is_named(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        run_paper(PaperConfig(runs=1, experiments=EPISODES), episode_fn=fake_episode, **kwargs)


def test_outputs_are_written(tmp_path: Path) -> None:
    res = _run()
    paths = write_outputs(res, tmp_path / "out")
    names = sorted(p.name for p in paths)
    assert names == [
        "cc_eta.png",
        "cc_vs_ev.png",
        "rate_convergence.png",
        "report.md",
        "results.json",
    ]
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert p.stat().st_size > 10_000
    assert json.loads((tmp_path / "out" / "results.json").read_text()) == res
    report = (tmp_path / "out" / "report.md").read_text()
    assert "| served vs sensing | +73.0% |" in report
    rel = res["comparisons"]["chance_constrained_vs_sensing"]["served_fraction"]["relative"]
    assert f"{100 * rel:+.1f}%" in report
    assert "![cc_eta](cc_eta.png)" in report
    assert "None resolved: no ranking checked above is reversed beyond 2 SE." in report
    assert "DIFFERS" not in report and "Not resolved" not in report


def test_report_says_plainly_when_the_ranking_differs(tmp_path: Path) -> None:
    res = _run(episode_fn=fake_episode_cc_worst)
    write_outputs(res, tmp_path)
    report = (tmp_path / "report.md").read_text()
    assert "does NOT rank the planners as the paper does" in report
    assert "**DIFFERS**" in report
    assert "- Paper: chance-constrained (eta 0.9) serves more customers than sensing." in report
    assert "Where the plans put vehicles" in report
    assert "oracle kept 3 vehicles waiting per horizon (0 in the first)" in report


def test_single_experiments_write_only_their_figure(tmp_path: Path) -> None:
    for experiment, figure in zip(
        EXPERIMENTS, ("rate_convergence.png", "cc_eta.png", "cc_vs_ev.png"), strict=True
    ):
        config = PaperConfig(runs=2, experiments=(experiment,), **SMALL)
        res = run_paper(config, episode_fn=fake_episode)
        assert set(res) - {"config", "comparisons", "estimation_comparisons"} == {experiment}
        out = tmp_path / experiment
        names = {p.name for p in write_outputs(res, out)}
        assert names == {"results.json", "report.md", figure}


def test_the_prior_is_the_rules_and_reaches_every_episode() -> None:
    from app.engine import exploring_prior
    from sim_client.scenarios import scenario

    for name in ("paper-campus", "mit-tech-square"):
        config = PaperConfig(runs=2, scenario=name, experiments=EPISODES)
        net = scenario(name).network()
        rule = exploring_prior(net, horizon=300.0, eta=0.9)
        cfg = config.to_dict()
        assert cfg["prior_rule"] == "exploring"
        assert cfg["prior"] == {
            "link_alpha": rule.link_alpha,
            "link_beta": 60.0,
            "fraction_a": 1.0,
            "fraction_b": 1.0,
        }
        # Every planner and eta of the experiment plans with the same prior.
        specs = episode_specs(config)
        assert {s.prior for s in specs} == {(rule.link_alpha, 60.0, 1.0, 1.0)}
        assert {s.scenario for s in specs} == {name}
    given = PaperConfig(runs=1, prior_link_alpha=1.0, customer_fraction=1.0).to_dict()
    assert (given["prior_rule"], given["prior"]["link_alpha"], given["customer_fraction"]) == (
        "given",
        1.0,
        1.0,
    )


def test_a_real_episode_plans_with_the_spec_prior_and_the_counter_starts_from_it() -> None:
    from sim_client.experiments import run_episode

    spec = episode_specs(PaperConfig(runs=1, experiments=("estimation",)))[1]
    assert spec.planner == "expected_value"
    explore = run_episode(spec)
    # The exploring prior: nobody waits in horizon 0.
    assert explore["waiting_first_horizon"] == 0.0
    flat = run_episode(EpisodeSpec(**{**spec.__dict__, "prior": (1.0, 60.0, 1.0, 1.0)}))
    assert flat["waiting_first_horizon"] == 5.0
    # The stationary counter's first sample depends on its prior, and only on it.
    assert explore["stationary_mse"][0] != flat["stationary_mse"][0]


def test_paired_estimation_and_oracle_comparisons() -> None:
    res = _run(runs=5)
    est = res["estimation_comparisons"]
    assert set(est) == {
        "expected_value_vs_sensing",
        "chance_constrained_vs_sensing",
        "stationary_counter_vs_sensing",
        "stationary_counter_vs_expected_value",
        "stationary_counter_vs_chance_constrained",
        "stationary_counter_vs_oracle",
    }
    assert all(p["n"] == 5 for p in est.values())
    oracle = res["comparisons"]["oracle_vs"]
    assert set(oracle) == {"sensing", "expected_value"} | {
        f"chance_constrained_{e:g}" for e in ETAS
    }


def test_sensitivity_runs_every_case_and_writes_its_table(tmp_path: Path) -> None:
    from sim_client.experiments._sensitivity import CASES, run_sensitivity, write_sensitivity

    res = run_sensitivity(PaperConfig(runs=3, seed=1), episode_fn=fake_episode)
    assert list(res["cases"]) == [name for name, _, _ in CASES]
    assert res["cases"]["flat prior"]["prior"]["link_alpha"] == 1.0
    assert res["cases"]["heavier prior"]["prior"]["link_beta"] == 600.0
    assert res["cases"]["base"]["prior"]["link_alpha"] < 0.05
    paths = write_sensitivity(res, tmp_path)
    text = (tmp_path / "sensitivity.md").read_text()
    assert all(f"| {name} |" in text for name, _, _ in CASES)
    assert json.loads(paths[0].read_text())["config"]["runs"] == 3
