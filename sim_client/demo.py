"""``make demo``: the service on its SQLite default, a simulated fleet against it, the dashboard.

Starts ``hailfleet serve`` as a child process on a fresh SQLite file, waits until it answers,
prints the dashboard's URL, then plays one simulated hour of the scenario over HTTP at `speed`
times real time, and keeps the service up (for the dashboard) until interrupted.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from app.engine import PLANNERS
from app.engine._validation import positive_float
from app.settings import DEFAULT_PLANNER
from sim_client.options import DispatchOptions
from sim_client.run import run_episode
from sim_client.scenarios import SCENARIOS

__all__ = ["demo"]


def _wait_healthy(url: str, proc: subprocess.Popen[bytes], timeout_s: float, log: Path) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ChildProcessError(
                f"hailfleet serve exited with status {proc.returncode} before it answered; "
                f"its log: {log}"
            )
        try:
            if httpx.get(f"{url}/healthz", timeout=1.0, trust_env=False).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise ChildProcessError(
        f"hailfleet serve did not answer on {url} within {timeout_s:.0f} s; its log: {log}"
    )


def _refuse_taken_port(port: int) -> None:
    """A port something already answers on would make the demo talk to that server."""
    with socket.socket() as probe:
        probe.settimeout(0.5)
        if probe.connect_ex(("127.0.0.1", port)) == 0:
            raise ValueError(
                f"--port: 127.0.0.1:{port} is taken (another hailfleet serve or demo?): "
                "stop it, or choose another --port"
            )


def demo(
    *,
    port: int = 8000,
    speed: float = 10.0,
    scenario: str = "paper-campus",
    planner: str = DEFAULT_PLANNER,
    seed: int = 0,
    directory: str | Path = ".demo",
    stay: bool = True,
    options: DispatchOptions | None = None,
    progress: bool = False,
) -> int:
    """Run the demo; returns the exit status.

    Parameters
    ----------
    port : int, default 8000
        Port of the service on 127.0.0.1.
    speed : float, default 10.0
        Simulated seconds per wall-clock second.
    scenario, planner : str
        What the fleet plays and how the service plans.
    seed : int, default 0
        Seeds the world.
    directory : path, default ".demo"
        Holds the demo's database and the service's log; emptied first.
    stay : bool, default True
        Keep the service running after the episode until interrupted.
    options : DispatchOptions, optional
        Eta, the prior and the sensors, for the service (as ``HAILFLEET_*`` variables) and
        the fleet alike; by default the service's own defaults and the paper's sensors.
    progress : bool, default False
        Show a bar of simulated time on stderr while the episode plays.

    Raises
    ------
    ValueError
        If the port is taken or an argument is out of range (before anything starts).
    ChildProcessError
        If the service does not start.
    """
    if planner not in PLANNERS or planner == "oracle":
        choices = [p for p in PLANNERS if p != "oracle"]
        raise ValueError(f"planner: the service plans with one of {choices}, not {planner!r}")
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {scenario!r}")
    positive_float(speed, "speed")
    _refuse_taken_port(port)
    work = Path(directory)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    opts = DispatchOptions() if options is None else options
    token = secrets.token_urlsafe(18)
    viewer = secrets.token_urlsafe(18)
    url = f"http://127.0.0.1:{port}"
    # In the fragment: browsers send no fragment to the server; the page moves it out of the
    # address bar (and so out of the history) before it reads anything.
    dashboard = f"{url}/dashboard#token={viewer}"
    env = {
        **os.environ,
        "HAILFLEET_DATABASE_URL": f"sqlite:///{(work / 'demo.db').resolve()}",
        "HAILFLEET_ADMIN_TOKEN": token,
        "HAILFLEET_VIEWER_TOKEN": viewer,
        "HAILFLEET_PLANNER": planner,
        **opts.environment(),
    }

    # A terminated demo (SIGTERM, e.g. from make under a timeout) stops its service too.
    def _stop(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _stop)
    exe = Path(sys.executable).with_name("hailfleet")
    command = [str(exe) if exe.exists() else "hailfleet", "serve", "--port", str(port)]
    with (work / "service.log").open("wb") as log:
        proc = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            _wait_healthy(url, proc, 60.0, work / "service.log")
            print(f"Dashboard: {dashboard}", flush=True)
            print(f"(admin token {token}; service log {work / 'service.log'})", flush=True)
            print(f"Playing one simulated hour of {scenario} at {speed:g}x real time ...")
            result = run_episode(
                scenario=scenario,
                planner=planner,
                seed=seed,
                url=url,
                admin_token=token,
                speed=speed,
                options=opts,
                progress=progress,
            )
            print(
                f"Done: {result.served} of {result.customers} customers served "
                f"({result.served_fraction:.0%}), max horizon cost {result.max_cost:g}."
            )
            if stay:
                print(f"The service stays up for the dashboard at {dashboard}; Ctrl-C ends.")
                while proc.poll() is None:
                    time.sleep(1.0)
        except KeyboardInterrupt:
            print("\nstopping")
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
            signal.signal(signal.SIGTERM, previous)
    return 0
