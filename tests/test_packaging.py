"""The image's inputs: the lock file pins what pyproject.toml asks for, and the build context
the Dockerfile copies from holds everything the package is built from.

No Docker daemon runs on the development and CI machines (and no base image can be pulled), so
the image itself is not built here; these tests check what the build would use.  The package is
built twice, from the repository and from only what the Dockerfile copies (after
``.dockerignore``), and the two wheels must hold the same files.
"""

from __future__ import annotations

import fnmatch
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"


def _pins() -> dict[str, tuple[Version, int]]:
    """Every ``name==version`` of the lock file, with the number of hashes given for it."""
    pins: dict[str, tuple[Version, int]] = {}
    name = None
    for line in LOCK.read_text().splitlines():
        stripped = line.strip()
        if m := re.match(r"^([A-Za-z0-9_.\-]+)==([^\s\\]+)", line):
            name = canonicalize_name(m.group(1))
            pins[name] = (Version(m.group(2)), 0)
        elif stripped.startswith("--hash=sha256:") and name is not None:
            version, hashes = pins[name]
            pins[name] = (version, hashes + 1)
    return pins


def _image_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"] + project["optional-dependencies"]["postgres"]
    return [Requirement(d) for d in deps]


def test_the_lock_pins_every_dependency_of_the_image_within_its_range() -> None:
    pins = _pins()
    assert pins, "requirements.lock pins nothing"
    for req in _image_requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not in requirements.lock: run `make lock`"
        version, _ = pins[name]
        assert req.specifier.contains(version, prereleases=True), (
            f"requirements.lock pins {req.name}=={version}, outside {req.specifier}: "
            "run `make lock`"
        )


def test_every_pin_carries_a_hash() -> None:
    unhashed = [name for name, (_, hashes) in _pins().items() if hashes == 0]
    assert not unhashed


def test_the_dockerfile_installs_from_the_lock_with_hashes() -> None:
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "COPY requirements.lock" in dockerfile
    assert "--require-hashes" in dockerfile and "-r requirements.lock" in dockerfile
    assert "pip install --no-deps ." in dockerfile


def _copied() -> list[str]:
    """The sources of the Dockerfile's COPY instructions (paths in the build context)."""
    sources: list[str] = []
    for line in (ROOT / "Dockerfile").read_text().splitlines():
        if line.startswith("COPY "):
            *srcs, _dest = line.split()[1:]
            sources += [s.rstrip("/") for s in srcs if not s.startswith("--")]
    return sources


def _ignored(path: str, rules: list[tuple[bool, str]]) -> bool:
    """Whether `.dockerignore` leaves `path` out of the context (the last matching rule wins;
    a rule matching a directory matches everything under it)."""
    parts = path.split("/")
    prefixes = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    ignored = False
    for include, pattern in rules:
        for prefix in prefixes:
            tail = pattern.removeprefix("**/")
            if fnmatch.fnmatchcase(prefix, pattern) or (
                pattern.startswith("**/") and fnmatch.fnmatchcase(prefix.split("/")[-1], tail)
            ):
                ignored = not include
                break
    return ignored


def _rules() -> list[tuple[bool, str]]:
    rules = []
    for line in (ROOT / ".dockerignore").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            rules.append((line.startswith("!"), line.removeprefix("!").rstrip("/")))
    return rules


def test_the_ignore_rules_read_as_docker_reads_them() -> None:
    rules = [(False, "*"), (True, "app"), (False, "**/__pycache__"), (False, "**/*.db")]
    assert _ignored("Makefile", rules)
    assert not _ignored("app/main.py", rules)
    assert _ignored("app/__pycache__/main.cpython-311.pyc", rules)
    assert _ignored("app/x/local.db", rules)
    assert _ignored("tests/test_x.py", rules)


def _tree(dest: Path, *, as_the_image_copies: bool) -> Path:
    """The repository's files (git's view: tracked or not ignored), copied to `dest`; only
    those the Dockerfile's COPY instructions take from the build context, if asked."""
    rules, sources = _rules(), _copied()
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for rel in listed:
        if not (ROOT / rel).is_file():
            continue
        if as_the_image_copies and (
            _ignored(rel, rules) or not any(rel == s or rel.startswith(s + "/") for s in sources)
        ):
            continue
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dest / rel)
    return dest


def _wheel_files(source: Path, out: Path) -> set[str]:
    build = source
    subprocess.run(
        [
            *(sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps"),
            *("--no-build-isolation", "--wheel-dir", str(out / "wheel"), str(build)),
        ],
        check=True,
        capture_output=True,
        timeout=240,
    )
    (wheel,) = (out / "wheel").glob("*.whl")
    with zipfile.ZipFile(wheel) as zf:
        return {n for n in zf.namelist() if ".dist-info/" not in n}


@pytest.mark.timeout(480)
def test_the_image_builds_the_same_package_as_the_repository(tmp_path: Path) -> None:
    repo = _tree(tmp_path / "repo", as_the_image_copies=False)
    context = _tree(tmp_path / "context", as_the_image_copies=True)
    from_repo = _wheel_files(repo, tmp_path / "a")
    from_context = _wheel_files(context, tmp_path / "b")
    assert from_repo - from_context == set()
    assert from_context - from_repo == set()
    needed = {"app/dashboard/static/index.html", "migrations/env.py", "app/scenarios/"}
    assert all(any(f.startswith(n) for f in from_context) for n in needed)
