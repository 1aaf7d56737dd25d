"""estimates.mcap: replay's steps as MCAP, for Foxglove and PlotJuggler (drag and drop).

One message per step on each of four channels, JSON messages (message encoding "json")
described by JSON Schemas (schema encoding "jsonschema"), flat fields, every message
stamped (log_time = publish_time) with its step's time in ns on the log's time base (the
`t` of estimates.csv; a step before the epoch of the log's clock is stamped 0):

- /rollcan/estimates: estimates.csv's row (rollcan.offline.replay.ESTIMATE_COLUMNS), each
  float the one the CSV's text stands for (both are Python's repr of it);
- /rollcan/inputs: the decoded inputs the step used (rollcan.estimation.signals.Inputs: SI
  units, ISO 8855), `dt` (s) and `valid` (the Input bits);
- /rollcan/warning: the warning level (0-3) and its name, wheel_lift (0/1) and
  time_to_rollover (s);
- /rollcan/faults: the faulty inputs' bits, 0/1 per input by name, and bus_fault (0/1).

JSON has no NaN or infinity: a value that is not finite is left out of its message (the
schema does not require it), and `read_columns` gives NaN for it. Needs mcap (the
`viewers` extra).
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np

import rollcan
from rollcan.estimation.signals import Estimator, Input, Inputs, States, WarningLevel
from rollcan.gateway.step import StepResult

EXTRA = "pip install 'rollcan[viewers]'"
ESTIMATES, INPUTS, WARNING, FAULTS = (
    "/rollcan/estimates",
    "/rollcan/inputs",
    "/rollcan/warning",
    "/rollcan/faults",
)
"""The channels' topics."""

_INPUT_FIELDS = tuple(f.name for f in dataclasses.fields(Inputs) if f.name != "valid")
"""The Inputs floats, in their dataclass order."""
_INPUT_NAMES = tuple((int(flag), (flag.name or "").lower()) for flag in Input)
_SOURCE_NAMES = [e.name for e in Estimator]
_LEVEL_NAMES = tuple(w.name for w in WarningLevel)
"""Warning level names by value (0-3)."""


def needs_mcap() -> Any:
    """The mcap package, or ValueError naming the extra."""
    try:
        import mcap.reader
        import mcap.writer
    except ImportError:
        raise ValueError(f"estimates.mcap needs the mcap package: {EXTRA}") from None
    return mcap


def _schema(title: str, fields: dict[str, dict[str, Any]], optional: Iterable[str]) -> bytes:
    """A JSON Schema (draft 2020-12) of a flat object of `fields`; all required but
    `optional` (the floats, which may be left out when not finite)."""
    left_out = set(optional)
    return json.dumps(
        {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": title,
            "type": "object",
            "properties": fields,
            "required": [name for name in fields if name not in left_out],
            "additionalProperties": False,
        }
    ).encode()


def _number(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


def _integer(description: str, lo: int, hi: int) -> dict[str, Any]:
    return {"type": "integer", "minimum": lo, "maximum": hi, "description": description}


_T = _number("step time, s of log time")
_BIT = (0, 1)


def estimates_schema(columns: tuple[str, ...]) -> bytes:
    """/rollcan/estimates: `columns` (t, the floats, then warning_level, wheel_lift,
    phi_source, vy_source, faults, as estimates.csv's)."""
    floats = columns[1:-5]
    level, lift, phi_source, vy_source, faults = columns[-5:]
    fields: dict[str, dict[str, Any]] = {columns[0]: _T}
    fields |= {name: _number("SI units, ISO 8855 (estimates.csv)") for name in floats}
    fields[level] = _integer("warning level: 0 NONE, 1 CAUTION, 2 WARNING, 3 CRITICAL", 0, 3)
    fields[lift] = _integer("1: the inner wheels estimated off the ground", *_BIT)
    for name in (phi_source, vy_source):
        fields[name] = {"type": "string", "enum": _SOURCE_NAMES, "description": "estimator"}
    fields[faults] = _integer("faulty inputs' bits", 0, int(sum(Input)))
    return _schema("rollcan.Estimates", fields, floats)


def inputs_schema() -> bytes:
    """/rollcan/inputs: t, dt, the Inputs floats and the valid bits."""
    fields = {"t": _T, "dt": _number("s since the step before")}
    fields |= {name: _number("SI units, ISO 8855 (Inputs)") for name in _INPUT_FIELDS}
    fields["valid"] = _integer("inputs marked valid (Input bits)", 0, int(sum(Input)))
    return _schema("rollcan.Inputs", fields, ("dt", *_INPUT_FIELDS))


def warning_schema() -> bytes:
    """/rollcan/warning: t, level, level_name, wheel_lift, time_to_rollover."""
    fields = {
        "t": _T,
        "level": _integer("0 NONE, 1 CAUTION, 2 WARNING, 3 CRITICAL", 0, 3),
        "level_name": {"type": "string", "enum": list(_LEVEL_NAMES)},
        "wheel_lift": _integer("1: the inner wheels estimated off the ground", *_BIT),
        "time_to_rollover": _number("s (left out while infinite)"),
    }
    return _schema("rollcan.Warning", fields, ("time_to_rollover",))


def faults_schema() -> bytes:
    """/rollcan/faults: t, the fault bits, 0/1 per input, bus_fault."""
    fields = {"t": _T, "faults": _integer("faulty inputs' bits", 0, int(sum(Input)))}
    fields |= {name: _integer("1: faulty this step", *_BIT) for _bit, name in _INPUT_NAMES}
    fields["bus_fault"] = _integer("1: FaultBus set in this step's frames", *_BIT)
    return _schema("rollcan.Faults", fields, ())


class _Floats:
    """',"k":v,...' of named floats: repr, JSON's number for every finite float and the
    text estimates.csv holds; a value that is not finite is left out."""

    def __init__(self, names: Iterable[str]) -> None:
        self.keys = tuple(f',"{name}":' for name in names)
        self.template = "".join(f"{key}%r" for key in self.keys)

    def text(self, values: Iterable[float]) -> str:
        floats = tuple(map(float, values))
        if all(map(math.isfinite, floats)):
            return self.template % floats
        return "".join(
            f"{k}{v!r}" for k, v in zip(self.keys, floats, strict=True) if math.isfinite(v)
        )


class StepMessages:
    """The four channels (topic, schema title, JSON Schema) and each step's messages on
    them, as JSON text: what estimates.mcap holds and the live view
    (rollcan.offline.foxglove_live) sends.

    `columns`: estimates.csv's (t, the float columns, then warning_level, wheel_lift,
    phi_source, vy_source, faults); `values`: States -> its float fields in the columns'
    order.
    """

    def __init__(
        self, columns: tuple[str, ...], values: Callable[[States], tuple[Any, ...]]
    ) -> None:
        self.channels: tuple[tuple[str, str, bytes], ...] = tuple(
            (topic, json.loads(schema)["title"], schema)
            for topic, schema in (
                (ESTIMATES, estimates_schema(columns)),
                (INPUTS, inputs_schema()),
                (WARNING, warning_schema()),
                (FAULTS, faults_schema()),
            )
        )
        self._values = values
        self._estimates = _Floats(columns[1:-5])
        lv, lf, ps, vs, fa = columns[-5:]
        self._estimates_tail = f',"{lv}":%d,"{lf}":%d,"{ps}":"%s","{vs}":"%s","{fa}":%d}}'
        self._inputs = _Floats(("dt", *_INPUT_FIELDS))
        self._input_values = operator.attrgetter(*_INPUT_FIELDS)
        self._t = f'{{"{columns[0]}":'
        self._faults: dict[tuple[int, int], str] = {}
        """(fault bits, bus fault) -> the faults message after its t."""

    def texts(self, result: StepResult) -> tuple[str, str, str, str]:
        """The step's messages, one per channel in the order of `channels`."""
        s, inputs = result.states, result.inputs
        now = repr(float(result.now))
        t = '{"t":' + now
        level, lift, faults = int(s.warning_level), int(s.wheel_lift), int(result.faults)
        names = (s.phi_source.name, s.vy_source.name)
        estimates = self._t + now + self._estimates.text(self._values(s))
        estimates += self._estimates_tail % (level, lift, *names, faults)
        values = (result.dt, *self._input_values(inputs))
        inputs_text = f'{t}{self._inputs.text(values)},"valid":{int(inputs.valid)}}}'
        ttr = float(s.time_to_rollover)
        warning = f'{t},"level":{level},"level_name":"{_LEVEL_NAMES[level]}"'
        warning += f',"wheel_lift":{lift}'
        warning += f',"time_to_rollover":{ttr!r}}}' if math.isfinite(ttr) else "}"
        key = (faults, int(result.bus_fault))
        tail = self._faults.get(key)
        if tail is None:
            bits = "".join(f',"{name}":{int(bool(faults & bit))}' for bit, name in _INPUT_NAMES)
            tail = self._faults[key] = f',"faults":{faults}{bits},"bus_fault":{key[1]}}}'
        return estimates, inputs_text, warning, t + tail


def stamp_ns(t: float) -> int:
    """A step time, s, as MCAP's (and Foxglove's) log time, ns (0 for a time before the
    clock's epoch)."""
    return max(0, round(t * 1e9))


class McapEstimates:
    """Writes each step's four messages into `path` (already a staged path: rollcan.files).

    `columns` and `values`: as StepMessages'.
    """

    def __init__(
        self,
        path: Path,
        columns: tuple[str, ...],
        values: Callable[[States], tuple[Any, ...]],
    ) -> None:
        mcap = needs_mcap()
        self._file: IO[bytes] = path.open("wb")  # atomic: a staged path (replay)
        self._writer = writer = mcap.writer.Writer(self._file)
        writer.start(profile="", library=f"rollcan {rollcan.__version__}")
        self._messages = StepMessages(columns, values)
        self._channels = []
        for topic, title, schema in self._messages.channels:
            schema_id = writer.register_schema(title, "jsonschema", schema)
            self._channels.append(writer.register_channel(topic, "json", schema_id))
        self._n = 0

    def write(self, result: StepResult) -> None:
        """The step's messages, stamped with its time."""
        ns, seq = stamp_ns(result.now), self._n
        add = self._writer.add_message
        for channel, text in zip(self._channels, self._messages.texts(result), strict=True):
            add(channel, log_time=ns, data=text.encode(), publish_time=ns, sequence=seq)
        self._n = seq + 1

    def close(self) -> None:
        """Write the summary and the footer (an MCAP without them is unfinished)."""
        try:
            self._writer.finish()
        finally:
            self._file.close()


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """/rollcan/estimates of an estimates.mcap as {column: float array}, as
    rollcan.offline.evaluate.read_columns gives estimates.csv's: one value a step in the
    order written, the numeric columns in the schema's order (the estimators' names
    skipped), NaN where a value was left out."""
    mcap = needs_mcap()
    with Path(path).open("rb") as f:
        reader = mcap.reader.make_reader(f)
        names: list[str] = []
        rows: list[dict[str, Any]] = []
        steps = reader.iter_messages(topics=[ESTIMATES], log_time_order=False)
        for schema, _channel, message in steps:  # in the order written: the steps'
            if not names and schema is not None:
                properties = json.loads(schema.data)["properties"]
                names = [n for n, p in properties.items() if p["type"] in ("number", "integer")]
            rows.append(json.loads(message.data))
    if not names:
        raise ValueError(f"{path}: no {ESTIMATES} messages (not an estimates.mcap of replay?)")
    nan = math.nan
    return {name: np.array([row.get(name, nan) for row in rows], dtype=float) for name in names}
