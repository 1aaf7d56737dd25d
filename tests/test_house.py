"""The repository's own text holds to its rules: every path it names is in the repository,
no tracker numbers or history, no measured timings in code (they rot: figures live in
docs/performance.md, written by scripts/bench), nothing in the package rewrites the README,
and the package writes files only through rollcan.files (atomically). Read from the files
of a clone or an unpacked sdist."""

from __future__ import annotations

import ast
import re
import tomllib
from collections import defaultdict
from pathlib import Path

import pytest

import rollcan

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = (".ci", "docs", "rollcan", "scripts", "systemd", "tests")
SKIP = {"__pycache__", ".venv", ".vm", "figures"}
TEXT = {".py", ".md", ".toml", ".service", ".network", ".netdev", ".in", ""}


def _files(folders: tuple[str, ...] = FOLDERS, top: bool = True) -> list[Path]:
    """The text files of `folders`, and of the top level with `top` (CHANGELOG.md, a
    history, aside)."""
    found = [p for p in ROOT.iterdir() if top and p.is_file() and p.suffix in TEXT]
    for folder in folders:
        for path in (ROOT / folder).rglob("*"):
            if path.is_file() and path.suffix in TEXT and not SKIP & set(path.parts):
                found.append(path)
    aside = ("CHANGELOG.md", "LICENSE", ".git", ".gitignore")
    return sorted(p for p in found if p.name not in aside)


def _lines(paths: list[Path]) -> list[tuple[str, int, str]]:
    return [
        (path.relative_to(ROOT).as_posix(), n, line)
        for path in paths
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
    ]


def _hits(pattern: re.Pattern[str], paths: list[Path]) -> list[str]:
    return [f"{f}:{n}: {line.strip()}" for f, n, line in _lines(paths) if pattern.search(line)]


def test_the_house_reads_its_own_tree() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in _files()}
    expected = {"README.md", "rollcan/cli/__init__.py", "docs/design.md", "tests/test_house.py"}
    assert expected <= names


# A path that starts at one of the repository's top-level folders.
_PATH = re.compile(
    r"(?<![\w./-])((?:\.ci|docs|rollcan|tests|scripts|dbc|examples|systemd)/[\w./*-]*[\w*])"
)


def test_every_path_named_is_in_the_repository() -> None:
    missing = []
    for f, n, line in _lines(_files()):
        for match in _PATH.finditer(line):
            ref = match.group(1)
            if "no-such" in ref:  # named to be missing
                continue
            # rollcan/data/<folder>/...: where the wheel carries a top-level file.
            shipped = ref.removeprefix("rollcan/data/")
            if not any(next(ROOT.glob(name), None) for name in (ref, shipped)):
                missing.append(f"{f}:{n}: {ref}")
    assert not missing, "\n".join(missing)


CODE = ("rollcan", "scripts", "tests")
HISTORY = (
    r"\bas (every \w+ )?(it )?(did )?before\b|\bused to\b|\bno longer\b|\bpreviously\b"
    r"|\bformerly\b|\bany ?more\b|\bthe old (code|version|way)\b"
)
_UNIT = r"[\d.]+ ?(ns|us|µs|ms|s)\b"
_SHORT = r"[\d.]+ ?(ns|us|µs|ms)\b"  # a cost per call (a fake clock's tick is seconds)
TIMING = (
    rf"(takes|took|costs?|~) ?(about )?{_UNIT}"
    rf"|{_SHORT} (a|an|per|each) (step|frame|call|message|iteration|example|row|wake-up)\b"
    r"|\bCPU time [\d.]|\b[\d.]+(-[\d.]+)?x (slower|faster)\b|\bmeasured (now|today)\b"
)


@pytest.mark.parametrize(
    ("pattern", "folders", "top"),
    [
        # Files outside the repository, tracker numbers: anywhere.
        (r"\bPAPER\.md|\bDESIGN\.md|\.\./shared|\bnotes/|\b[Ii]ssues? ?#?\d+", FOLDERS, True),
        (f"(?i){HISTORY}", CODE, False),  # code says what is, not what was
        (f"(?i){TIMING}", CODE, False),  # a measured timing in code
        (r"README\.md", ("rollcan",), False),  # the package does not rewrite the README
    ],
    ids=["outside-or-tracker", "history", "timing", "readme"],
)
def test_no_line_says(pattern: str, folders: tuple[str, ...], top: bool) -> None:
    hits = _hits(re.compile(pattern), _files(folders, top))
    assert not hits, "\n".join(hits)


WRITES = re.compile(
    r"\.write_(text|bytes)\(|\.open\(\s*[\"'][wax]|\bopen\([^)]*,\s*[\"'][wax]b?[\"']"
    r"|\.savefig\(|\bcan\.Logger\("
)


def test_the_package_writes_files_only_through_rollcan_files() -> None:
    """A write in the package outside rollcan/files.py goes to a `staged.path(...)`
    (rollcan.files.Staged), or says on its line why it is atomic (`# atomic: ...`: a
    buffer in memory, a private scratch folder)."""
    package = [p for p in _files(("rollcan",), False) if p.suffix == ".py"]
    hits = [
        f"{f}:{n}: {line.strip()}"
        for f, n, line in _lines(package)
        if f != "rollcan/files.py"
        and WRITES.search(line)
        and "# atomic:" not in line
        and "staged.path(" not in line
    ]
    assert not hits, "\n".join(hits)


def _definitions(folder: str) -> dict[str, list[str]]:
    """Public class name -> the modules of `folder` that define one at top level."""
    where: dict[str, list[str]] = defaultdict(list)
    for path in (ROOT / folder).rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                where[node.name].append(path.relative_to(ROOT).as_posix())
    return where


@pytest.mark.parametrize("folder", ["rollcan", "tests"])
def test_each_class_is_defined_once(folder: str) -> None:
    twice = {name: paths for name, paths in _definitions(folder).items() if len(paths) > 1}
    assert not twice


def test_the_version_is_written_once() -> None:
    """rollcan.__version__ is the version: pyproject reads it, and the wheel file names in
    the docs are of that version (a release that forgets them fails here)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and project["project"]["dynamic"] == ["version"]
    dynamic = project["tool"]["setuptools"]["dynamic"]["version"]
    assert dynamic == {"attr": "rollcan.__version__"}
    named = {m.group(1) for _, _, line in _lines(_files()) for m in _WHEEL.finditer(line)}
    assert named == {rollcan.__version__}


_WHEEL = re.compile(r"rollcan-(\d[\w.]*)-py3-none-any\.whl")
