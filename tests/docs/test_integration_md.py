"""docs/integration.md's examples, run in order against a fresh ``hailfleet serve``.

The server is a real process on a free loopback port, on a new SQLite database, with the
environment the page's "Running the service" block exports.  Every console block is run (curl
emulated with httpx; the page's Python clients run as files), and each output must be the one
the page shows, ids, tokens and plan timings aside (:mod:`tests.docs.integration_doc` says how
blocks are marked and compared).  Set ``HAILFLEET_DOC_OUTPUTS=FILE`` to have every command and
the output the server gave written to FILE, for refreshing the page.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jsonschema_rs
import pytest

from tests.docs.integration_doc import (
    Block,
    DocRunner,
    blocks,
    commands,
    matches,
    mismatch,
    mismatches,
)
from tests.e2e.server import Server

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "integration.md"
SCHEMAS = ROOT / "docs" / "ws-schemas"


def _page() -> list[Block]:
    return blocks(DOC.read_text(encoding="utf-8"))


def test_every_console_block_is_run_and_every_python_client_is_a_file() -> None:
    page = _page()
    consoles = [b for b in page if b.lang == "console"]
    assert len(consoles) >= 10
    for block in consoles:
        assert commands(block), f"line {block.line}: a console block with no command"
    python = [b for b in page if b.lang == "python"]
    assert python and all(b.directive("file") for b in python)
    json_blocks = [b for b in page if b.lang == "json"]
    assert all(
        b.directive("file") or b.directive("schema") or b.directive("stream-snapshot") is not None
        for b in json_blocks
    )


def test_commands_continue_over_backslashes_and_open_quotes() -> None:
    page = blocks(
        "text\n\n<!-- doctest: vars V=id -->\n```console\n"
        "$ curl -s -X POST $U/v1 \\\n    -H 'A: b' \\\n    -d '{\"a\": 1,\n      \"b\": 2}'\n"
        '{"id":"x"}\n$ curl -s $U/v2\nline one\nline two\n```\n'
    )
    assert [(b.lang, b.directive("vars")) for b in page] == [("console", "V=id")]
    first, second = commands(page[0])
    assert (
        first.text == "curl -s -X POST $U/v1      -H 'A: b'      -d '{\"a\": 1,\n      \"b\": 2}'"
    )
    assert (first.expected, second.expected) == ('{"id":"x"}', "line one\nline two")
    with pytest.raises(ValueError, match="just before a block"):
        blocks("<!-- doctest: env -->\nprose\n```sh\nexport A=1\n```\n")
    with pytest.raises(ValueError, match="unknown directive"):
        blocks("<!-- doctest: skip -->\n```console\n$ true\n```\n")


def test_the_comparison_masks_only_what_varies() -> None:
    shown = '{"plan": {"horizon": 1, "compute_ms": 4.2}, "nodes": [{"node": "n00"}, ...]}'
    assert matches(
        shown, '{"plan":{"horizon":1,"compute_ms":17.5},"nodes":[{"node":"n00"},{"node":"n01"}]}'
    )
    assert not matches(shown, '{"plan":{"horizon":2,"compute_ms":4.2},"nodes":[{"node":"n00"}]}')
    assert not matches("4 wait n21 []", "4 wait n28 []")
    assert not matches('{"clock":120.0}', '{"clock":120.0}\nmore')


@pytest.mark.timeout(180)
def test_the_examples_give_the_outputs_shown(tmp_path: Path) -> None:
    page = _page()
    env = DocRunner.server_env(page)
    env.pop("HAILFLEET_DATABASE_URL", None)
    admin = env.pop("HAILFLEET_ADMIN_TOKEN")
    workdir = tmp_path / "examples"
    workdir.mkdir()
    database = f"sqlite:///{tmp_path / 'hailfleet.db'}"
    with Server(database, admin, env=env, log_dir=tmp_path) as server:
        runner = DocRunner(page, server.url, workdir)
        steps = runner.run()
        assert runner.variables["ADMIN"] == admin, "the examples' ADMIN is not the server's"
        snapshots = [b for b in page if b.directive("stream-snapshot") is not None]
        snapshot = runner.stream_snapshot() if snapshots else ""

    dump = os.environ.get("HAILFLEET_DOC_OUTPUTS")
    if dump:
        Path(dump).write_text(
            "".join(f"line {s.line}\n$ {s.command}\n{s.actual}\n\n" for s in steps)
            + f"stream snapshot\n{snapshot}\n",
            encoding="utf-8",
        )
    assert len(steps) >= 15
    problems = list(mismatches(steps))
    for block in snapshots:
        if not matches(block.text, snapshot):
            problems.append(mismatch(block.line, "the /v1/stream snapshot", block.text, snapshot))
    assert not problems, "\n".join(problems)


def test_the_json_examples_validate_against_the_message_schemas() -> None:
    checked = 0
    for block in _page():
        name = block.directive("schema")
        if name:
            schema = json.loads((SCHEMAS / name).read_text(encoding="utf-8"))
            jsonschema_rs.validator_for(schema).validate(json.loads(block.text))
            checked += 1
    assert checked
