"""What the tests that keep simulated logs in pytest's cache key them by."""

from __future__ import annotations

import hashlib
from pathlib import Path

import rollcan.sim


def sim_key() -> str:
    """Hash of the simulator's sources: a changed plant or sensor model regenerates."""
    digest = hashlib.sha256()
    for path in sorted(Path(rollcan.sim.__file__).parent.glob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]
