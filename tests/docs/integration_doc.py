"""docs/integration.md as a script: its examples parsed, run against a live server, compared.

The page is ordinary Markdown; HTML comments that GitHub does not render tell the runner what a
block is for.  ``<!-- doctest: NAME ARGS -->`` applies to the fenced block that follows it:

``server``
    a ``sh`` block whose ``export HAILFLEET_...=...`` lines are the server's environment (the
    database is replaced by a fresh SQLite file).
``env``
    a ``sh`` block whose ``export NAME=VALUE ...`` sets the examples' variables
    (``HAILFLEET_URL`` becomes the live server's).
``file NAME``
    the block is the file NAME, written to the examples' directory before anything runs.
``vars NAME=field ...``
    after the (console) block, NAME is the ``field`` of its last command's JSON output; the
    value the page shows and the value the server gave are told apart from then on (the
    server's is replaced by the page's before comparing).
``background COMMAND``
    COMMAND (``python FILE ARGS``) starts here, before the block's commands, and runs until a
    console block runs the same command line: that block's output is what it printed.
``schema FILE``
    the (JSON) block validates against ``docs/ws-schemas/FILE``.
``stream-snapshot``
    the (JSON) block is compared with the first ``/v1/stream`` message after every example ran.

Every ``console`` block is run, command by command (``$`` lines, continued by a trailing ``\\``
or an open quote), in the page's order; what follows a command up to the next one is its
expected output.  Commands are ``curl`` (a few options, emulated with httpx, so no ``curl``
binary is needed) or ``python FILE ARGS`` (a file of the page, run with this interpreter);
anything else fails.  ``$NAME`` are the variables; ``127.0.0.1:8000`` becomes the live server's
address.  Outputs are compared with whitespace around JSON punctuation ignored, ``...`` in the
page matching anything, and plan timings (``compute_ms``) masked.
"""

from __future__ import annotations

import json
import math
import os
import re
import shlex
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import httpx

__all__ = [
    "Block",
    "DocRunner",
    "Mismatch",
    "Step",
    "blocks",
    "commands",
    "matches",
    "mismatch",
    "mismatches",
    "squeeze",
]

DOC_HOST = "127.0.0.1:8000"
"""The address the page shows for the service."""
TIMEOUT_S = 20.0
"""The longest any one command, request or wait may take."""
SETTLE_S = 0.8
"""How long a background client must stay silent after a command before the next one runs: the
WebSockets look for changes every 0.2 s, so each change shows before the next command makes
another."""

_DIRECTIVE = re.compile(r"^<!-- doctest: ([a-z-]+)(?: (.*?))? -->\s*$")
_FENCE = re.compile(r"^```(\S*)\s*$")
_VARIABLE = re.compile(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)\}?")
_TIMING = re.compile(r'("compute_ms"\s*:\s*)-?[0-9][0-9.eE+-]*')
_KNOWN = {"server", "env", "file", "vars", "background", "schema", "stream-snapshot"}


class Mismatch(AssertionError):
    """An output of the page differs from the live server's."""


@dataclass
class Block:
    """A fenced block, with the directives written just before it."""

    lang: str
    text: str
    line: int
    directives: list[tuple[str, str]] = field(default_factory=list)

    def directive(self, name: str) -> str | None:
        return next((arg for n, arg in self.directives if n == name), None)


@dataclass
class Command:
    line: int
    text: str
    expected: str


def blocks(markdown: str) -> list[Block]:
    """Every fenced block of `markdown`, in order, with its directives."""
    out: list[Block] = []
    pending: list[tuple[str, str]] = []
    lines = markdown.splitlines()
    i = 0
    while i < len(lines):
        directive = _DIRECTIVE.match(lines[i])
        fence = _FENCE.match(lines[i])
        if directive is not None:
            name, arg = directive.group(1), directive.group(2) or ""
            if name not in _KNOWN:
                raise ValueError(f"line {i + 1}: unknown directive {name!r}")
            pending.append((name, arg))
        elif fence is not None:
            start = i
            i += 1
            body = []
            while i < len(lines) and lines[i].rstrip() != "```":
                body.append(lines[i])
                i += 1
            if i == len(lines):
                raise ValueError(f"line {start + 1}: unclosed fence")
            out.append(Block(fence.group(1), "\n".join(body) + "\n", start + 2, pending))
            pending = []
        elif lines[i].strip() and pending:
            raise ValueError(f"line {i + 1}: a doctest directive must come just before a block")
        i += 1
    if pending:
        raise ValueError("a doctest directive at the end of the page, before no block")
    return out


def _complete(text: str) -> bool:
    if text.endswith("\\"):
        return False
    try:
        shlex.split(text, comments=True)
    except ValueError:  # an open quote
        return False
    return True


def commands(block: Block) -> list[Command]:
    """The commands of a console block and the output shown after each."""
    lines = block.text.splitlines()
    out: list[Command] = []
    i = 0
    while i < len(lines):
        if not lines[i].startswith("$ "):
            raise ValueError(f"line {block.line + i}: output before any command")
        start, text = i, lines[i][2:]
        while not _complete(text):
            i += 1
            if i == len(lines):
                raise ValueError(f"line {block.line + start}: the command never ends")
            text = text[:-1] + " " + lines[i] if text.endswith("\\") else text + "\n" + lines[i]
        i += 1
        expected = []
        while i < len(lines) and not lines[i].startswith("$ "):
            expected.append(lines[i])
            i += 1
        out.append(Command(block.line + start, text, "\n".join(expected)))
    return out


# -- comparing ----------------------------------------------------------------------------


def squeeze(text: str) -> str:
    """`text` with plan timings masked, no whitespace around JSON punctuation, and every other
    run of whitespace one space.

    >>> squeeze('{"a": 1,\\n "compute_ms": 4.2}  (HTTP 200)')
    '{"a":1,"compute_ms":#}(HTTP 200)'
    """
    text = _TIMING.sub(r"\g<1>#", text)
    text = re.sub(r"\s*([{}\[\],:()])\s*", r"\1", text)
    return re.sub(r"\s+", " ", text).strip()


# A JSON number with a fraction or an exponent, where squeezed JSON has a value.
_FLOAT = re.compile(
    r"(?<=[:\[,])-?[0-9]+(?:\.[0-9]+(?:[eE][+-]?[0-9]+)?|[eE][+-]?[0-9]+)(?=[,\]}])"
)
# Floats the page shows agree with the server's to this relative tolerance: the last bits of
# a sum depend on the machine's vector instructions (numpy picks them at run time).
_REL_TOL = 1e-9


def matches(expected: str, actual: str) -> bool:
    """Whether `actual` is what the page shows as `expected` (``...`` in it matching anything,
    floats to a relative ``1e-9``).

    >>> matches('{"nodes": [{"id": "n00"}, ...]}', '{"nodes":[{"id":"n00"},{"id":"n01"}]}')
    True
    >>> matches('{"nodes": [{"id": "n00"}, ...]}', '{"nodes":[{"id":"n01"},{"id":"n00"}]}')
    False
    >>> matches('{"x": -0.7536056525990418}', '{"x":-0.7536056525990396}')
    True
    >>> matches('{"x": 0.75}', '{"x":0.76}'), matches('{"x": 0.75}', '{"x":"0.75"}')
    (False, False)
    """
    pattern, shown = [], []
    for i, part in enumerate(squeeze(expected).split("...")):
        if i:
            pattern.append(".*?")
        at = 0
        for number in _FLOAT.finditer(part):
            pattern.append(re.escape(part[at : number.start()]))
            pattern.append(r"(-?[0-9][0-9.eE+-]*)")
            shown.append(float(number.group()))
            at = number.end()
        pattern.append(re.escape(part[at:]))
    found = re.fullmatch("".join(pattern), squeeze(actual), re.DOTALL)
    if found is None:
        return False
    try:
        given = [float(g) for g in found.groups()]
    except ValueError:
        return False
    return all(
        math.isclose(a, b, rel_tol=_REL_TOL, abs_tol=1e-12)
        for a, b in zip(shown, given, strict=True)
    )


# -- running ------------------------------------------------------------------------------


def _no_proxy_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.lower().endswith("_proxy")}
    env["NO_PROXY"] = env["no_proxy"] = "127.0.0.1,localhost"
    env["PYTHONUNBUFFERED"] = "1"
    return env


class _Background:
    """A command running in the background, its output collected line by line."""

    def __init__(self, argv: list[str], cwd: Path) -> None:
        self.lines: list[str] = []
        self.process = subprocess.Popen(
            argv,
            cwd=cwd,
            env=_no_proxy_env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, n: int, timeout: float = TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout
        while len(self.lines) < n and time.monotonic() < deadline:
            if self.process.poll() is not None and not self._reader.is_alive():
                return
            time.sleep(0.05)

    def settle(self, quiet: float = SETTLE_S, timeout: float = TIMEOUT_S) -> None:
        """Wait until nothing has been printed for `quiet` seconds."""
        deadline = time.monotonic() + timeout
        seen, since = len(self.lines), time.monotonic()
        while time.monotonic() - since < quiet and time.monotonic() < deadline:
            time.sleep(0.05)
            if len(self.lines) != seen:
                seen, since = len(self.lines), time.monotonic()

    def stop(self) -> str:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10.0)
        self._reader.join(10.0)
        return "\n".join(self.lines)


@dataclass
class Step:
    """One command as run: where it is, what the page shows, what the server said."""

    line: int
    command: str
    expected: str
    actual: str


class DocRunner:
    """Runs the examples of one page against one live server, in order.

    `url` is the server's; `workdir` is where the page's files are written and its commands
    run.  :meth:`run` returns every step, to be compared (:func:`mismatches`).
    """

    def __init__(self, page: list[Block], url: str, workdir: Path) -> None:
        self.page = page
        self.url = url
        self.host = url.removeprefix("http://").rstrip("/")
        self.workdir = workdir
        self.variables: dict[str, str] = {}
        self.replacements: dict[str, str] = {}
        """The server's values of the page's varying ones (ids, tokens) -> the page's."""
        self.background: dict[str, _Background] = {}
        self.steps: list[Step] = []
        self.client = httpx.Client(timeout=TIMEOUT_S, trust_env=False)

    # -- the page's set-up ---------------------------------------------------------------

    @staticmethod
    def server_env(page: list[Block]) -> dict[str, str]:
        """The ``HAILFLEET_*`` variables the ``server`` block exports."""
        env: dict[str, str] = {}
        for block in page:
            if block.directive("server") is not None:
                assert "hailfleet serve" in block.text, "the server block starts no server"
                env.update(_exports(block.text))
        assert env, "the page has no `server` block"
        return env

    def write_files(self) -> None:
        for block in self.page:
            name = block.directive("file")
            if name:
                (self.workdir / name).write_text(block.text, encoding="utf-8")

    # -- running -------------------------------------------------------------------------

    def run(self) -> list[Step]:
        self.write_files()
        try:
            for block in self.page:
                self._block(block)
            if self.background:
                raise Mismatch(f"started but never shown: {sorted(self.background)}")
        finally:
            for job in self.background.values():
                job.stop()
            self.client.close()
        return self.steps

    def _block(self, block: Block) -> None:
        if block.directive("env") is not None:
            for name, value in _exports(block.text).items():
                if name == "HAILFLEET_URL":
                    assert value == f"http://{DOC_HOST}", f"HAILFLEET_URL is {value}"
                    value = self.url
                self.variables[name] = value
        background = block.directive("background")
        if background:
            argv = self._argv(background, block.line)
            job = _Background(self._python(argv, block.line), self.workdir)
            job.wait_for(1)  # connected: its first message printed
            if not job.lines:
                raise Mismatch(f"line {block.line}: `{background}` printed nothing:\n{job.stop()}")
            self.background[background] = job
        if block.lang == "console":
            cmds = commands(block)
            assert cmds, f"line {block.line}: a console block with no command"
            for cmd in cmds:
                self._command(cmd)
            spec = block.directive("vars")
            if spec:
                self._learn(spec, cmds[-1], block.line)

    def _command(self, cmd: Command) -> None:
        line = " ".join(cmd.text.split())
        if line in self.background:
            job = self.background.pop(line)
            job.wait_for(len([x for x in cmd.expected.splitlines() if x.strip()]))
            job.settle()  # anything more it would print
            actual = job.stop()
        else:
            argv = self._argv(cmd.text, cmd.line)
            if argv[0] == "curl":
                actual = self._curl(argv[1:], cmd.line)
            elif argv[0] == "python":
                actual = self._run_python(argv, cmd.line)
            else:
                raise ValueError(f"line {cmd.line}: cannot run {argv[0]!r}")
            for job in self.background.values():
                job.settle()
        for server_value, page_value in self.replacements.items():
            actual = actual.replace(server_value, page_value)
        self.steps.append(Step(cmd.line, line, cmd.expected, actual))

    def _argv(self, text: str, line: int) -> list[str]:
        def expand(match: re.Match[str]) -> str:
            name = match.group(1)
            if name not in self.variables:
                raise ValueError(f"line {line}: ${name} is not set by the page")
            return self.variables[name]

        return [
            part.replace(DOC_HOST, self.host)
            for part in shlex.split(_VARIABLE.sub(expand, text), comments=True)
        ]

    def _python(self, argv: list[str], line: int) -> list[str]:
        if argv[0] != "python" or len(argv) < 2 or not (self.workdir / argv[1]).is_file():
            raise ValueError(f"line {line}: not `python FILE ...` of a file of the page")
        return [sys.executable, *argv[1:]]

    def _run_python(self, argv: list[str], line: int) -> str:
        done = subprocess.run(
            self._python(argv, line),
            cwd=self.workdir,
            env=_no_proxy_env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            timeout=TIMEOUT_S,
            check=False,
        )
        return done.stdout

    def _curl(self, args: list[str], line: int) -> str:
        """What ``curl -s`` with these arguments prints (the few options the page uses)."""
        method, url, data, write_out = None, None, None, ""
        headers: list[tuple[str, str]] = []
        it = iter(args)
        for arg in it:
            if arg == "-s":
                continue
            if arg == "-X":
                method = next(it)
            elif arg == "-H":
                name, _, value = next(it).partition(":")
                headers.append((name.strip(), value.strip()))
            elif arg == "-d":
                value = next(it)
                if value.startswith("@"):
                    # curl -d @FILE sends the file without its carriage returns and newlines.
                    raw = (self.workdir / value[1:]).read_bytes()
                    data = raw.replace(b"\r", b"").replace(b"\n", b"")
                else:
                    data = value.encode()
            elif arg == "-w":
                write_out = next(it)
            elif arg.startswith("-") or url is not None:
                raise ValueError(f"line {line}: curl {arg!r} is not supported here")
            else:
                url = arg
        if url is None:
            raise ValueError(f"line {line}: curl without a URL")
        if data is not None and not any(n.lower() == "content-type" for n, _ in headers):
            headers.append(("Content-Type", "application/x-www-form-urlencoded"))
        method = method or ("POST" if data is not None else "GET")
        response = self.client.request(method, url, headers=headers, content=data)
        extra = write_out.replace("%{http_code}", str(response.status_code)).replace("\\n", "\n")
        return response.text + extra

    def _learn(self, spec: str, cmd: Command, line: int) -> None:
        shown, got = json.loads(cmd.expected), json.loads(self.steps[-1].actual)
        for pair in spec.split():
            name, _, key = pair.partition("=")
            self.variables[name] = got[key]
            if got[key] != shown[key]:
                self.replacements[got[key]] = shown[key]
        # Compare the step again now that the page's values stand for the server's.
        step = self.steps[-1]
        for server_value, page_value in self.replacements.items():
            step.actual = step.actual.replace(server_value, page_value)

    def stream_snapshot(self) -> str:
        """The first ``/v1/stream`` message now, with the page's ids for the server's."""
        from websockets.sync.client import connect

        token = self.variables.get("VIEWER") or self.variables["ADMIN"]
        with connect(
            f"ws://{self.host}/v1/stream",
            additional_headers={"Authorization": f"Bearer {token}"},
            max_size=2**24,
            open_timeout=TIMEOUT_S,
            proxy=None,
        ) as ws:
            text = ws.recv(timeout=TIMEOUT_S)
        assert isinstance(text, str)
        for server_value, page_value in self.replacements.items():
            text = text.replace(server_value, page_value)
        return text


def _cut(text: str, limit: int = 2000) -> str:
    return text if len(text) <= limit else text[:limit] + f" ... ({len(text)} characters)"


def mismatch(line: int, what: str, expected: str, actual: str) -> str:
    """One difference, as a failure reports it (long outputs cut)."""
    return (
        f"docs/integration.md line {line}: {what}\n"
        f"--- the page shows\n{_cut(expected)}\n--- the server gave\n{_cut(actual)}\n"
    )


def mismatches(steps: list[Step]) -> Iterator[str]:
    """A report of every step whose output differs from the page's."""
    for step in steps:
        if not matches(step.expected, step.actual):
            yield mismatch(step.line, f"$ {step.command}", step.expected, step.actual)


def _exports(text: str) -> Mapping[str, str]:
    """``NAME=VALUE`` of every ``export`` line of a shell block."""
    out: dict[str, str] = {}
    for raw in text.splitlines():
        words = shlex.split(raw, comments=True)
        if words[:1] == ["export"]:
            for word in words[1:]:
                name, sep, value = word.partition("=")
                assert sep, f"export {word!r} sets nothing"
                out[name] = value
    return out
