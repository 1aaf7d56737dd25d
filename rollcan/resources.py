"""Files rollcan ships beside its code: the project DBC, vehicles, examples, systemd, docs.

In the repository they live at its top level (`dbc/`, `examples/`, `systemd/`, `docs/`),
one copy each; the wheel carries the same files under `rollcan/data/` (setup.py copies
them at build time: no symlinks, nothing to keep in step by hand). `data_path` finds a
file in either place, so the code reads the same path from a wheel and from a clone::

    data_path("examples/foreign_car/rollcan.toml")
    data_path("systemd/rollcan.service")

Files that belong to the package itself (`rollcan/data/vehicles/`) are found the same way.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SHIPPED = {
    "dbc": ("*.dbc",),
    "examples": ("**/*.toml", "**/*.dbc", "**/LICENSE.*"),
    "systemd": ("*.service", "*.network", "*.netdev", "*.toml"),
    "docs": ("*.md", "figures/*.png"),
}
"""Top-level folders of the repository the wheel carries under rollcan/data/, with the
glob patterns of the files it takes from each (docs/figures: the plots docs/results.md and
docs/adaptation.md show)."""

PROJECT_DBC = "dbc/rollcan.dbc"


def package_data() -> Path:
    """rollcan/data/ of the installed package."""
    return Path(str(resources.files("rollcan"))) / "data"


def checkout_root() -> Path:
    """The repository's top level when rollcan runs from a clone (an editable install)."""
    return Path(__file__).resolve().parents[1]


def data_path(relative: str) -> Path:
    """The shipped file or folder `relative` (e.g. "systemd/rollcan.service").

    The package's copy if it has one (a wheel), else the clone's top-level file. Raises
    FileNotFoundError naming both places when neither has it.
    """
    packaged = package_data() / relative
    if packaged.exists():
        return packaged
    checkout = checkout_root() / relative
    if checkout.exists():
        return checkout
    raise FileNotFoundError(f"rollcan data file {relative!r}: neither {packaged} nor {checkout}")


def project_dbc_path() -> Path:
    """The project DBC (vehicle inputs and rollcan's outputs)."""
    return data_path(PROJECT_DBC)
