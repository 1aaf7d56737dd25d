"""`rollcan replay --estimates mcap`: estimates.mcap read back with the mcap library, held to
estimates.csv of the same replay value for value, and read by `rollcan evaluate`."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from rollcan.cli import main
from rollcan.estimation.signals import Estimator, Input, Inputs, States, WarningLevel
from rollcan.gateway.step import StepResult
from rollcan.jsonable import dumps, jsonable
from rollcan.offline import estimates_mcap
from rollcan.offline.evaluate import estimates_path, evaluate, read_columns
from rollcan.offline.fleet import ENTRY_FILE, replay_one
from rollcan.offline.replay import ESTIMATE_COLUMNS, estimate_line, replay, state_values

TOPICS = ("/rollcan/estimates", "/rollcan/inputs", "/rollcan/warning", "/rollcan/faults")
SOURCES = ("phi_source", "vy_source")
INTEGERS = ("warning_level", "wheel_lift", "faults")


@dataclasses.dataclass
class McapRun:
    log: Path
    truth: Path
    csv_dir: Path
    mcap_dir: Path
    rows: list[dict[str, str]]
    steps: list[StepResult]
    """Each step of the mcap replay as on_step saw it (its inputs copied then)."""


@pytest.fixture(scope="module")
def run(scenario_files, tmp_path_factory) -> McapRun:
    files = scenario_files("fishhook", seed=3)
    out = tmp_path_factory.mktemp("mcap")
    replay(files.log, out / "csv", progress=None)
    steps: list[StepResult] = []

    def keep(result: StepResult) -> None:
        steps.append(dataclasses.replace(result, inputs=dataclasses.replace(result.inputs)))

    summary = replay(files.log, out / "mcap", progress=None, on_step=keep, estimates="mcap")
    assert summary.estimates_file == "estimates.mcap"
    with (out / "csv" / "estimates.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    return McapRun(files.log, files.truth, out / "csv", out / "mcap", rows, steps)


def messages(path: Path) -> dict[str, list]:
    """topic -> [(schema, channel, message, decoded JSON)] in the file's order."""
    by_topic: dict[str, list] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(
                (schema, channel, message, json.loads(message.data))
            )
    return by_topic


def test_one_message_per_step_on_each_channel_at_the_steps_times(run: McapRun) -> None:
    by_topic = messages(run.mcap_dir / "estimates.mcap")
    assert set(by_topic) == set(TOPICS)
    times = [float(row["t"]) for row in run.rows]
    assert len(times) == len(run.steps) > 100
    assert times == [s.now for s in run.steps]
    for topic in TOPICS:
        found = by_topic[topic]
        assert len(found) == len(times), topic
        for k, ((schema, channel, message, body), t) in enumerate(zip(found, times, strict=True)):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert message.log_time == message.publish_time == round(t * 1e9)
            assert abs(message.log_time / 1e9 - t) < 1e-9
            assert message.sequence == k
            assert body["t"] == t
        stamps = [m.log_time for _, _, m, _ in found]
        assert stamps == sorted(set(stamps))  # one per step, in time order


def test_the_file_is_whole_with_its_summary_and_crcs(run: McapRun) -> None:
    """Every record read in order with the CRCs checked; the summary (statistics, summary
    offsets: what a viewer seeks to first) and the footer are there."""
    with (run.mcap_dir / "estimates.mcap").open("rb") as f:
        reader = StreamReader(f, emit_chunks=False, validate_crcs=True)
        kinds = Counter(type(record).__name__ for record in reader.records)
    assert kinds["Message"] == 4 * len(run.rows)
    assert kinds["Statistics"] == kinds["Footer"] == kinds["Header"] == 1
    assert kinds["SummaryOffset"] > 0 and kinds["ChunkIndex"] > 0


def test_the_estimates_channel_holds_the_csv_rows_value_for_value(run: McapRun) -> None:
    """Exactly: both texts are Python's repr of the same float (no tolerance)."""
    found = messages(run.mcap_dir / "estimates.mcap")["/rollcan/estimates"]
    compared = 0
    for row, (*_, body) in zip(run.rows, found, strict=True):
        assert list(body) == [c for c in ESTIMATE_COLUMNS if math.isfinite(_number(row[c]))]
        for column in ESTIMATE_COLUMNS:
            text = row[column]
            if column in SOURCES:
                assert body[column] == text
            elif column in INTEGERS:
                assert body[column] == int(text) and isinstance(body[column], int)
            elif math.isfinite(float(text)):
                assert body[column] == float(text) and repr(float(text)) == repr(body[column])
                compared += 1
            else:
                assert column not in body  # JSON has no NaN: left out
    assert compared > 20 * len(run.rows)
    levels = {int(row["warning_level"]) for row in run.rows}
    assert len(levels) > 1  # the fishhook warns: the levels are not all one value


def _number(text: str) -> float:
    """A CSV field as a float, or 0 for an estimator's name (always in the message)."""
    try:
        return float(text)
    except ValueError:
        return 0.0


def test_the_inputs_channel_holds_the_inputs_each_step_used(run: McapRun) -> None:
    found = messages(run.mcap_dir / "estimates.mcap")["/rollcan/inputs"]
    moving = 0
    for step, (*_, body) in zip(run.steps, found, strict=True):
        expected = {"t": step.now, "dt": step.dt}
        for f in dataclasses.fields(step.inputs):
            value = getattr(step.inputs, f.name)
            expected[f.name] = int(value) if f.name == "valid" else float(value)
        assert body == {k: v for k, v in expected.items() if math.isfinite(v)}
        moving += body["wheel_fl"] > 5.0 and body["ay_m"] != 0.0
    assert moving > len(found) / 2  # real decoded values, not the zeros before the frames


def test_the_warning_and_faults_channels_are_the_steps(run: McapRun) -> None:
    by_topic = messages(run.mcap_dir / "estimates.mcap")
    warnings, faults = by_topic["/rollcan/warning"], by_topic["/rollcan/faults"]
    seen_faults = 0
    for step, row, (*_, w), (*_, f) in zip(run.steps, run.rows, warnings, faults, strict=True):
        level = int(row["warning_level"])
        assert w["level"] == level == int(step.states.warning_level)
        assert w["level_name"] == WarningLevel(level).name
        assert w["wheel_lift"] == int(row["wheel_lift"])
        ttr = step.states.time_to_rollover
        assert w.get("time_to_rollover", math.inf) == ttr
        bits = int(row["faults"])
        assert f["faults"] == bits == int(step.faults)
        assert f["bus_fault"] == int(step.bus_fault)
        for flag in Input:
            assert f[(flag.name or "").lower()] == int(bool(bits & flag)), flag
        seen_faults += bits != 0
    assert 0 < seen_faults < len(faults)  # the first steps, before every input has come


_KEYWORDS = {"type", "enum", "minimum", "maximum", "description"}
_TYPES = {"number": (int, float), "integer": (int,), "string": (str,)}


def _check(schema: dict, body: dict) -> None:
    """`body` against a flat object schema of the keywords `_KEYWORDS` (all it uses)."""
    assert set(body) <= set(schema["properties"])  # additionalProperties: false
    assert set(schema["required"]) <= set(body)
    for name, value in body.items():
        rule = schema["properties"][name]
        assert set(rule) <= _KEYWORDS, rule
        assert isinstance(value, _TYPES[rule["type"]]) and not isinstance(value, bool), name
        assert rule.get("minimum", -math.inf) <= value if rule["type"] != "string" else True
        assert value <= rule.get("maximum", math.inf) if rule["type"] != "string" else True
        assert value in rule.get("enum", [value]), name


def test_each_channel_has_a_json_schema_of_its_fields_types(run: McapRun) -> None:
    by_topic = messages(run.mcap_dir / "estimates.mcap")
    for topic, found in by_topic.items():
        schema = json.loads(found[0][0].data)
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert schema["type"] == "object" and schema["additionalProperties"] is False
        assert set(schema) == {"$schema", "title", "type", "properties", "required"} | {
            "additionalProperties"
        }
        assert set(schema["required"]) <= set(schema["properties"]), topic
        for *_, body in found:
            _check(schema, body)
    estimates = json.loads(by_topic["/rollcan/estimates"][0][0].data)["properties"]
    assert list(estimates) == list(ESTIMATE_COLUMNS)
    kinds = {name: rule["type"] for name, rule in estimates.items()}
    assert {kinds[s] for s in SOURCES} == {"string"}
    assert {kinds[c] for c in INTEGERS} == {"integer"}
    assert {kinds[c] for c in ESTIMATE_COLUMNS[:-5]} == {"number"}


def test_evaluate_reads_the_mcap_to_the_csv_figures(run: McapRun, capsys) -> None:
    assert estimates_path(run.mcap_dir) == run.mcap_dir / "estimates.mcap"
    assert estimates_path(run.csv_dir) == run.csv_dir / "estimates.csv"
    from_csv = read_columns(run.csv_dir / "estimates.csv")
    from_mcap = read_columns(run.mcap_dir / "estimates.mcap")
    assert list(from_mcap) == list(from_csv)
    for name, values in from_csv.items():
        assert values.tolist() == from_mcap[name].tolist(), name
    a = evaluate(run.csv_dir / "estimates.csv", run.truth, skip=1.0)
    b = evaluate(run.mcap_dir / "estimates.mcap", run.truth, skip=1.0)
    assert dumps(jsonable(a)) == dumps(jsonable(b))
    assert a.figure("E2_phi").rms > 0
    printed = []
    for folder in (run.csv_dir, run.mcap_dir):
        assert main(["evaluate", str(folder), str(run.truth), "--json"]) == 0
        printed.append(capsys.readouterr().out)
    assert printed[0] == printed[1] and '"E2_phi"' in printed[0]


def test_the_cli_writes_it_and_the_per_frame_path_gives_the_same_bytes(
    run: McapRun, tmp_path
) -> None:
    out = tmp_path / "cli"
    args = ["replay", str(run.log), "-o", str(out), "--estimates", "mcap", "--per-frame"]
    assert main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["estimates.mcap", "output.log", "summary.json"]
    assert json.loads((out / "summary.json").read_text())["estimates_file"] == "estimates.mcap"
    mcap = (out / "estimates.mcap").read_bytes()
    assert mcap == (run.mcap_dir / "estimates.mcap").read_bytes()  # per frame = columnar


def test_an_interrupted_mcap_replay_leaves_no_file(run: McapRun, tmp_path) -> None:
    seen = []

    def stop(result: StepResult) -> None:
        seen.append(result.now)
        if len(seen) == 200:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        replay(run.log, tmp_path, progress=None, on_step=stop, estimates="mcap")
    assert list(tmp_path.iterdir()) == []  # no estimates.mcap, no staging folder


def test_the_fleet_writes_each_logs_mcap(run: McapRun, tmp_path) -> None:
    entry = replay_one(str(run.log), "fishhook", str(tmp_path), None, "k-mcap", "mcap")
    assert entry["status"] == "ok", entry
    out = tmp_path / "fishhook"
    record = json.loads((out / ENTRY_FILE).read_text())
    size = (out / "estimates.mcap").stat().st_size
    assert record["outputs"]["estimates.mcap"] == size > 0
    assert (out / "estimates.mcap").read_bytes() == (run.mcap_dir / "estimates.mcap").read_bytes()


def _without_mcap(code: str) -> subprocess.CompletedProcess:
    prelude = "import sys; sys.modules['mcap'] = None\nfrom rollcan.cli import main\n"
    return subprocess.run([sys.executable, "-c", prelude + code], capture_output=True, text=True)


def test_without_mcap_replay_and_evaluate_name_the_extra(run: McapRun, tmp_path) -> None:
    out = tmp_path / "out"
    proc = _without_mcap(
        f"sys.exit(main(['replay', {str(run.log)!r}, '-o', {str(out)!r}, '--estimates', 'mcap']))"
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == (
        "error: estimates.mcap needs the mcap package: pip install 'rollcan[viewers]'\n"
    )
    assert not out.exists() or list(out.iterdir()) == []
    proc = _without_mcap(f"sys.exit(main(['evaluate', {str(run.mcap_dir)!r}, {str(run.truth)!r}]))")
    assert proc.returncode == 2
    assert proc.stderr == (
        "error: estimates.mcap needs the mcap package: pip install 'rollcan[viewers]'\n"
    )
    assert estimates_mcap.EXTRA in proc.stderr
    fleet = tmp_path / "fleet"
    logs = str(run.log.parent)  # a folder of logs: a fleet
    proc = _without_mcap(
        f"sys.exit(main(['replay', {logs!r}, '-o', {str(fleet)!r}, '--estimates', 'mcap']))"
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.endswith(
        "error: estimates.mcap needs the mcap package: pip install 'rollcan[viewers]'\n"
    )
    assert not list(fleet.rglob("estimates*"))  # refused before any log


def _strict(text: str) -> float:
    raise AssertionError(f"{text} in a message: not JSON")


def test_values_that_are_not_finite_are_left_out_and_the_rest_kept_to_the_bit(tmp_path) -> None:
    """Steps of awkward floats (NaN, infinities, subnormals, -0.0) written and read back:
    strict JSON, every finite value the CSV's, every other left out (NaN on reading)."""
    rng = np.random.default_rng(5)
    specials = [0.0, -0.0, 5e-324, -1e300, math.nan, math.inf, -math.inf, 0.1, 1 / 3]
    floats = [f for f in States.__slots__ if isinstance(getattr(States(), f), float)]
    inputs_floats = [f.name for f in dataclasses.fields(Inputs) if f.name != "valid"]
    steps = []
    for k in range(300):
        states, inputs = States(), Inputs(valid=Input(k % 512))
        for obj, names in ((states, floats), (inputs, inputs_floats)):
            for name in names:
                value = float(rng.normal(0, 10.0 ** rng.integers(-8, 8)))
                setattr(obj, name, specials[k % len(specials)] if k % 3 == 0 else value)
        states.warning_level = WarningLevel(k % 4)
        states.phi_source, states.vy_source = Estimator(k % 9), Estimator((k + 4) % 9)
        steps.append(StepResult(1.7e9 + k / 100, 0.01, inputs, states, Input((k * 7) % 512)))
    path = tmp_path / "estimates.mcap"
    writer = estimates_mcap.McapEstimates(path, ESTIMATE_COLUMNS, state_values)
    for step in steps:
        writer.write(step)
    writer.close()
    by_topic: dict[str, list] = {}
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            body = json.loads(message.data, parse_constant=_strict)
            by_topic.setdefault(channel.topic, []).append((message.log_time, body))
    left_out = 0
    for step, (ns, body), (_, inputs), (_, warning) in zip(
        steps, *(by_topic[t] for t in TOPICS[:3]), strict=True
    ):
        assert ns == round(step.now * 1e9)
        line = estimate_line(step).rstrip("\r\n").split(",")
        for column, text in zip(ESTIMATE_COLUMNS, line, strict=True):
            if column in SOURCES:
                assert body[column] == text
            elif math.isfinite(float(text)):
                assert body[column] == float(text)
                assert column in INTEGERS or repr(body[column]) == text
            else:
                assert column not in body
                left_out += 1
        for name in inputs_floats:
            value = getattr(step.inputs, name)
            assert inputs.get(name, math.nan) == value or not math.isfinite(value), name
            assert (name in inputs) == math.isfinite(value)
        ttr = step.states.time_to_rollover
        assert warning.get("time_to_rollover", math.nan) == ttr or not math.isfinite(ttr)
        assert ("time_to_rollover" in warning) == math.isfinite(ttr)
    assert left_out > 300  # the specials were there to leave out
    columns = estimates_mcap.read_columns(path)
    for column in ESTIMATE_COLUMNS:
        if column in SOURCES:
            assert column not in columns
            continue
        values = [float(estimate_line(s).split(",")[ESTIMATE_COLUMNS.index(column)]) for s in steps]
        expected = [v if math.isfinite(v) else math.nan for v in values]
        assert np.array_equal(columns[column], expected, equal_nan=True), column


def test_log_time_is_the_step_time_in_ns_and_never_before_zero() -> None:
    assert estimates_mcap.stamp_ns(1.7e9 + 0.01) == round((1.7e9 + 0.01) * 1e9)
    assert estimates_mcap.stamp_ns(12.345) == 12_345_000_000
    assert estimates_mcap.stamp_ns(-0.5) == 0  # MCAP's times are unsigned
