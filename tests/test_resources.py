"""Shipped files: found from a clone as from a wheel, real files, the project DBC parses."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from rollcan.resources import SHIPPED, checkout_root, data_path, project_dbc_path

ROOT = Path(__file__).resolve().parents[1]


def test_every_shipped_pattern_matches_real_files_of_the_checkout() -> None:
    assert checkout_root() == ROOT
    for folder, patterns in SHIPPED.items():
        for pattern in patterns:
            files = [p for p in (ROOT / folder).glob(pattern) if p.is_file()]
            assert files, f"{folder}/{pattern} matches nothing"
            for path in files:
                assert not path.is_symlink(), f"{path} is a symlink (a wheel needs real files)"
                assert data_path(path.relative_to(ROOT).as_posix()) == path


def _shipped() -> set[Path]:
    return {
        path
        for folder, patterns in SHIPPED.items()
        for pattern in patterns
        for path in (ROOT / folder).glob(pattern)
        if path.is_file()
    }


def test_what_a_shipped_doc_links_in_the_repository_is_shipped_too() -> None:
    """docs/results.md shows docs/figures/*.png: the wheel carries them beside it."""
    shipped = _shipped()
    linked = 0
    for doc in sorted(p for p in shipped if p.suffix == ".md"):
        for target in re.findall(r"\]\(([^)#\s]+)", doc.read_text(encoding="utf-8")):
            if "://" in target or target.startswith("mailto:"):
                continue
            path = (doc.parent / target).resolve()
            if path.is_relative_to(ROOT / "docs"):
                linked += 1
                assert path in shipped, f"{doc.relative_to(ROOT)} links {target}: not shipped"
    assert linked >= 14  # the figures of docs/results.md at least


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="not a git checkout (an sdist)")
def test_no_symlink_is_tracked() -> None:
    """git mode 120000 is a symlink: without core.symlinks it checks out as a text file."""
    listed = subprocess.run(
        ["git", "ls-files", "-s"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    assert not [line for line in listed.splitlines() if line.startswith("120000")]


def test_project_dbc_parses_with_both_output_messages() -> None:
    db = cantools.database.load_file(project_dbc_path())
    assert {"ROLLCAN_STATE", "ROLLCAN_WARNING"} <= {m.name for m in db.messages}


def test_a_missing_file_names_both_places() -> None:
    with pytest.raises(FileNotFoundError) as caught:
        data_path("systemd/no-such.service")
    assert "rollcan/data/systemd/no-such.service" in str(caught.value)
    assert str(ROOT / "systemd/no-such.service") in str(caught.value)


def test_a_missing_extra_is_one_line_naming_it(tmp_path) -> None:
    """Without vehiclemodels (the sim extra), simulate says which extra to install."""
    code = (
        "import sys; sys.modules['vehiclemodels'] = None\n"  # import raises ModuleNotFoundError
        "from rollcan.cli import main\n"
        f"sys.exit(main(['simulate', 'straight', '-o', {str(tmp_path)!r}]))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 2
    assert (
        proc.stderr
        == "error: rollcan simulate needs the 'sim' extra: pip install \"rollcan[sim]\"\n"
    )
