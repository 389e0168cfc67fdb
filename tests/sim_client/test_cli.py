"""The ``hailfleet-sim`` command line: fast help, one-line errors, the new ``run`` options."""

from __future__ import annotations

import io
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from sim_client import cli

ROOT = Path(__file__).resolve().parents[2]
HEAVY = (
    "numpy",
    "scipy",
    "ortools",
    "matplotlib",
    "joblib",
    "app.engine",
    "app.scenarios",
    "sim_client.world",
    "sim_client.experiments",
    "sim_client.run",
)


def _heavy_modules_after(code: str) -> list[str]:
    """The heavy modules a fresh interpreter has loaded after running `code`."""
    probe = (
        "import json, sys\n"
        f"{code}\n"
        f"heavy = {HEAVY!r}\n"
        "print(json.dumps(sorted(m for m in sys.modules if any(m == h or m.startswith(h + '.') "
        "for h in heavy))))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env=env,
        check=True,
    )
    loaded: list[str] = json.loads(done.stdout.strip().splitlines()[-1])
    return loaded


def test_importing_the_cli_imports_nothing_heavy() -> None:
    assert _heavy_modules_after("import sim_client.cli") == []


@pytest.mark.parametrize(
    "argv",
    [["--help"], ["run", "--help"], ["demo", "--help"], ["load", "--help"], ["network", "-h"]],
)
def test_help_imports_nothing_heavy(argv: list[str]) -> None:
    code = (
        "from sim_client.cli import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
    )
    assert _heavy_modules_after(code) == []


def test_the_parsers_names_are_their_sources() -> None:
    from app.engine import PLANNERS
    from app.settings import DEFAULT_PLANNER
    from sim_client.run import PLANNER_ALIASES
    from sim_client.scenarios import SCENARIOS

    assert cli.PLANNERS == PLANNERS
    assert set(cli.PLANNERS) | set(cli.PLANNER_ALIASES) == set(PLANNER_ALIASES)
    assert cli.DEFAULT_PLANNER == DEFAULT_PLANNER
    assert tuple(SCENARIOS) == cli.SCENARIOS


def test_experiment_is_built_only_when_chosen(capsys: pytest.CaptureFixture[str]) -> None:
    parser = cli._parser()
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--help"])
    assert exit_.value.code == 0
    assert "reproduce the paper's experiments" in capsys.readouterr().out
    args = parser.parse_args(["experiment", "report", "some-dir"])
    assert (args.command, args.experiment_command, args.dir) == ("experiment", "report", "some-dir")


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    assert err.startswith("hailfleet-sim")
    return err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--vehicles", "0"], "--vehicles must be 1 or more"),
        (["run", "--duration", "0"], "--duration must be a positive number"),
        (["run", "--duration", "-60"], "--duration must be a positive number"),
        (["run", "--duration", "nan"], "--duration must be a positive number"),
        (["run", "--duration", "600", "--until", "900"], "--until must be a simulated time"),
        (["run", "--speed", "0"], "--speed must be a positive factor"),
        (["run", "--network", "no/such/net.json"], "--network: no such file: no/such/net.json"),
        (
            ["run", "--network", "x.json", "--scenario", "paper-campus"],
            "--network and --scenario: give one",
        ),
        (["run", "--keep-network"], "--keep-network: only with --url"),
        (["run", "--vehicles", "34"], "exceeds the 33 nodes of paper-campus"),
        (["run", "--eta", "1.5"], "eta must be a float in (0, 1)"),
        (["demo", "--speed", "0"], "--speed must be a positive factor"),
        (["demo", "--port", "0"], "--port must be in 1..65535"),
        (["network", "generate", "--nodes", "1"], "n_nodes must be >= 2"),
        (["network", "generate", "-o", "no/such/dir/net.json"], "-o: no directory"),
        (["experiment", "report", "no-such-dir"], "no no-such-dir/results.json"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(argv) == 2
    assert message in _one_line_error(capsys)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--planner", "greedy"], "argument --planner: invalid choice: 'greedy'"),
        (["run", "--vehicles", "five"], "argument --vehicles: invalid int value"),
        (["demo", "--planner", "oracle"], "argument --planner: invalid choice: 'oracle'"),
        (["bogus"], "invalid choice: 'bogus'"),
        (["run", "--no-such-option"], "unrecognized arguments: --no-such-option"),
        (["experiment", "paper"], "the following arguments are required: --out"),
    ],
)
def test_usage_errors_are_one_line_too(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    err = _one_line_error(capsys)
    assert message in err and "--help" in err


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("command", ["run", "load"])
def test_no_service_at_the_url_is_one_line(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"http://127.0.0.1:{_closed_port()}"
    assert cli.main([command, "--url", url, "--admin-token", "t"]) == 2
    err = _one_line_error(capsys)
    assert f"nothing answers at {url}" in err and "start hailfleet serve" in err


@pytest.mark.parametrize("url", ["foo", "ftp://127.0.0.1:8000", "http://"])
def test_a_url_that_is_not_http_is_one_line(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "--url", url, "--admin-token", "t"]) == 2
    assert "url:" in _one_line_error(capsys)


def test_a_missing_token_with_a_url_is_one_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("HAILFLEET_ADMIN_TOKEN", raising=False)
    assert cli.main(["run", "--url", "http://127.0.0.1:8000"]) == 2
    assert "--admin-token (or HAILFLEET_ADMIN_TOKEN) is required" in _one_line_error(capsys)


def test_a_service_failing_mid_run_is_one_line_and_exit_1(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from sim_client import run as run_module
    from sim_client.transports.http import ServiceError

    def failing(**_kwargs: object) -> object:
        raise ServiceError("report of vehicle v1 batch 7: gave up after 6 attempts;\nlast: 503")

    monkeypatch.setattr(run_module, "run_episode", failing)
    assert cli.main(["run"]) == 1
    assert "gave up after 6 attempts; last: 503" in _one_line_error(capsys)


def test_ctrl_c_is_one_line_and_exit_130(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from sim_client import run as run_module

    def interrupted(**_kwargs: object) -> object:
        raise KeyboardInterrupt

    monkeypatch.setattr(run_module, "run_episode", interrupted)
    assert cli.main(["run"]) == 130
    assert "interrupted" in _one_line_error(capsys)


def test_a_bug_still_shows_its_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    from sim_client import run as run_module

    def buggy(**_kwargs: object) -> object:
        raise KeyError("not a user error")

    monkeypatch.setattr(run_module, "run_episode", buggy)
    with pytest.raises(KeyError):
        cli.main(["run"])


def test_progress_only_on_a_terminal_and_never_with_quiet() -> None:
    from sim_client.options import show_progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    assert show_progress(False, Terminal()) is True
    assert show_progress(True, Terminal()) is False
    assert show_progress(False, io.StringIO()) is False
    closed = io.StringIO()
    closed.close()  # isatty() raises ValueError
    assert show_progress(False, closed) is False


@pytest.mark.parametrize(("quiet", "tty", "shown"), [(False, True, True), (True, True, False)])
def test_run_asks_for_progress_on_a_terminal_unless_quiet(
    quiet: bool, tty: bool, shown: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sim_client import run as run_module

    original = run_module.run_episode
    seen: dict[str, object] = {}

    def fake(**kwargs: object) -> object:
        seen.update(kwargs)
        return original(planner="sensing", until=60.0)

    monkeypatch.setattr(run_module, "run_episode", fake)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty, raising=False)
    assert cli.main(["run", *(["--quiet"] if quiet else [])]) == 0
    assert seen["progress"] is shown


def test_run_prints_only_json_on_stdout_and_nothing_on_stderr(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli.main(["run", "--planner", "sensing", "--until", "300"]) == 0
    out, err = capsys.readouterr()
    assert set(json.loads(out)) >= {"customers", "served", "served_fraction"}
    assert err == ""


def _network_file(tmp_path: Path, nodes: int = 20, seed: int = 4) -> Path:
    path = tmp_path / "city.json"
    assert (
        cli.main(
            ["network", "generate", "--nodes", str(nodes), "--seed", str(seed), "-o", str(path)]
        )
        == 0
    )
    return path


def test_run_plays_a_network_file_with_its_fleet_and_duration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from sim_client import run as run_module

    path = _network_file(tmp_path)
    original = run_module.run_episode
    results: list[object] = []

    def keep(**kwargs: object) -> object:
        result = original(**kwargs)  # type: ignore[arg-type]
        results.append(result)
        return result

    monkeypatch.setattr(run_module, "run_episode", keep)
    argv = ["run", "--network", str(path), "--vehicles", "7", "--duration", "600"]
    assert cli.main([*argv, "--planner", "ev"]) == 0
    summary = json.loads(capsys.readouterr().out)
    (result,) = results
    assert summary["customers"] == result.customers == result.served + result.walked  # type: ignore[attr-defined]
    assert result.duration_s == 600.0  # type: ignore[attr-defined]
    assert len(result.horizon_costs) == 2  # type: ignore[attr-defined]
    # Seven vehicles for the episode's 630 s (600 s and the last customers' 30 s wait).
    assert sum(result.vehicle_s.values()) == pytest.approx(7 * 630.0)  # type: ignore[attr-defined]


def test_a_network_file_with_too_few_nodes_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _network_file(tmp_path, nodes=8)
    capsys.readouterr()
    assert cli.main(["run", "--network", str(path)]) == 2
    err = _one_line_error(capsys)
    assert str(path) in err and "needs at least 10" in err


@pytest.mark.timeout(120)
def test_a_wrong_token_is_one_line_for_run_and_load(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.conftest import ADMIN
    from tests.e2e.server import Server

    with Server(f"sqlite:///{tmp_path / 'token.db'}", ADMIN, log_dir=tmp_path) as srv:
        for command in ("run", "load"):
            assert cli.main([command, "--url", srv.url, "--admin-token", "not-it"]) == 2
            err = _one_line_error(capsys)
            assert "refused the token (HTTP 401" in err and "HAILFLEET_ADMIN_TOKEN" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["experiment", "paper", "--runs", "2", "--out", "OUT"],
        ["experiment", "sensitivity", "--runs", "2", "--out", "OUT"],
        ["experiment", "report", "OUT"],
        ["experiment", "drift", "--runs", "2", "--out", "OUT"],
    ],
)
def test_the_experiments_without_matplotlib_name_the_extra_and_do_nothing(
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import importlib.util

    out = tmp_path / "out"
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "matplotlib" else real(name, *a),
    )
    assert cli.main([str(out) if a == "OUT" else a for a in argv]) == 2
    err = _one_line_error(capsys)
    assert "matplotlib" in err and "pip install 'hailfleet[experiments]'" in err
    assert not out.exists()
