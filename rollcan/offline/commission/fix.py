"""The user's config with only the keys commissioning changes altered, each commented.

`fixed_text(text, report, config)` edits the TOML text line by line (tomllib cannot write,
and a rewrite would lose the user's comments and order): in each `[inputs.NAME]` table a
changed key's line is replaced, or a new one added at the table's end, below a comment
giving the evidence; swapped inputs swap their table headers. A factor that is a unit's
ratio changes `unit`, any other `scale` (a sign flip of a table without one adds
`scale = -1`); an offset changes `offset` (SI units, added after the scale). A config
without [inputs] (the project DBC's built-in mapping) gets the built-in tables written out
first. The result is loaded as a config before it is returned (FixError if it does not).
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from rollcan.gateway.config import config_from_dict, project_mapping_tables
from rollcan.gateway.schema import UNITS, GatewayConfig
from rollcan.offline.commission.analysis import Report
from rollcan.offline.commission.findings import Correction

MARK = "# rollcan commission:"
_GROUPS = {
    "angle": ("rad", "deg"),
    "rate": ("rad/s", "deg/s"),
    "speed": ("m/s", "km/h", "mph"),
    "accel": ("m/s^2", "g"),
}
_GROUP_OF = {
    "delta_f": "angle",
    "yaw_rate": "rate",
    "roll_rate": "rate",
    "ay_m": "accel",
    "ax_m": "accel",
    "wheel_fl": "speed",
    "wheel_fr": "speed",
    "wheel_rl": "speed",
    "wheel_rr": "speed",
}
_HEADER = re.compile(r"^\s*\[\s*inputs\s*\.\s*(\"?)([A-Za-z0-9_]+)\1\s*\]\s*(#.*)?$")
_ANY_HEADER = re.compile(r"^\s*\[")


class FixError(ValueError):
    """The config cannot be corrected by editing its text (say what to change instead)."""


def toml_value(value: Any) -> str:
    """A TOML literal of a str, bool, int or float."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string of printable text is a TOML basic string
    if isinstance(value, float):
        return repr(float(f"{value:.9g}"))
    return str(value)


def table_text(name: str, table: dict[str, Any]) -> str:
    """`[inputs.NAME]` and its keys, one a line."""
    lines = [f"[inputs.{name}]"] + [f"{k} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _unit_for(group: str | None, old_unit: str, factor: float) -> str | None:
    """The unit of `group` whose SI factor is |factor| times `old_unit`'s, if any."""
    if group is None:
        return None
    target = abs(factor) * UNITS[old_unit or _GROUPS[group][0]]
    for unit in _GROUPS[group]:
        if math.isclose(UNITS[unit], target, rel_tol=1e-3):
            return unit
    return None


def _changes(name: str, table: dict[str, Any], c: Correction) -> dict[str, Any]:
    """The keys of input table `table` that correction `c` sets, with their values."""
    out: dict[str, Any] = {}
    scale = float(table.get("scale", 1.0))
    unit = str(table.get("unit", ""))
    if not math.isclose(c.factor, 1.0, rel_tol=1e-9):
        new_unit = _unit_for(_GROUP_OF.get(name), unit, c.factor)
        if new_unit is not None and new_unit != (unit or None):
            out["unit"] = new_unit
            if c.factor < 0:
                out["scale"] = -scale
        elif new_unit is not None and c.factor < 0:
            out["scale"] = -scale
        else:
            out["scale"] = float(f"{scale * c.factor:.6g}")
    offset = float(table.get("offset", 0.0))
    new_offset = c.factor * offset + c.offset
    if not math.isclose(new_offset, offset, rel_tol=1e-9, abs_tol=1e-12):
        out["offset"] = float(f"{new_offset:.6g}")
    if c.period is not None:
        out["period"] = c.period
        if "timeout" in table and float(table["timeout"]) < c.period:
            out["timeout"] = 5 * c.period
    return out


def _tables(lines: list[str]) -> dict[str, tuple[int, int]]:
    """Input table name -> (header line, end line exclusive)."""
    spans: dict[str, tuple[int, int]] = {}
    current: str | None = None
    start = 0
    for i, line in enumerate(lines):
        if _ANY_HEADER.match(line):
            if current is not None:
                spans[current] = (start, i)
            m = _HEADER.match(line)
            current, start = (m.group(2), i) if m else (None, i)
    if current is not None:
        spans[current] = (start, len(lines))
    return spans


def fixed_text(text: str, report: Report, config: GatewayConfig, base_dir: Path) -> str:
    """The corrected config (see the module docstring); `base_dir`: the config's folder."""
    data = tomllib.loads(text)
    if "inputs" not in data:
        tables = project_mapping_tables()
        text = text.rstrip("\n") + ("\n\n" if text.strip() else "")
        text += f"{MARK} the built-in mapping of the project DBC, written out\n"
        text += "\n".join(table_text(n, t) for n, t in tables.items())
        data = tomllib.loads(text)
    inputs = data["inputs"]
    lines = text.split("\n")
    spans = _tables(lines)
    edits: dict[int, list[str]] = {}  # line -> replacement lines
    after: dict[int, list[str]] = {}  # line -> lines added below it
    for name, c in report.corrections.items():
        if name not in inputs:
            continue
        if name not in spans:
            raise FixError(f"inputs.{name}: not a [inputs.{name}] table: change it by hand: {c}")
        head, end = spans[name]
        changes = _changes(name, inputs[name], c)
        last = head
        for i in range(head + 1, end):
            if lines[i].strip() and not lines[i].lstrip().startswith("#"):
                last = i
        for key, value in changes.items():
            comment = f"{MARK} {c.why}" if c.why else MARK
            new = [comment, f"{key} = {toml_value(value)}"]
            pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
            hit = next((i for i in range(head + 1, end) if pattern.match(lines[i])), None)
            if hit is not None:
                edits[hit] = new
            else:
                after.setdefault(last, []).extend(new)
    for table, name in report.renames.items():
        if table not in spans:
            raise FixError(f"inputs.{table}: not a [inputs.{table}] table: rename it by hand")
        head = spans[table][0]
        edits[head] = [f"{MARK} this table's signal is {name}'s", f"[inputs.{name}]"]
    out: list[str] = []
    for i, line in enumerate(lines):
        out.extend(edits.get(i, [line]))
        out.extend(after.get(i, []))
    result = "\n".join(out)
    config_from_dict(tomllib.loads(result), "corrected config", base_dir)
    return result
