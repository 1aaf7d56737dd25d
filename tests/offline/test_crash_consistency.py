"""Crash consistency: `rollcan replay` interrupted anywhere never leaves data it calls done.

A run of one log, and a fleet of three with `--workers 2`, is interrupted at a random point
(SIGKILL or SIGINT to its whole process group, at a random time after it first touches
OUT; or a random `ulimit -f`, RLIMIT_FSIZE set in the child), twice in a row, then run
to its end. OUT starts empty, holding another config's complete outputs, or
this config's. After every interruption:

- every file under a final name is whole: byte for byte (JSON: but for wall-clock times)
  one that a complete run of one of the two configs writes, never a part of one;
- a summary.json stands beside the set it describes, a fleet-entry.json beside its log's
  set, a fleet.json beside every log's set (or names the logs that are not ok);
- a run that says ok (status 0, or an entry with status "ok") has exactly the outputs of
  an uninterrupted run.

The last, uninterrupted run must end with status 0 and exactly those outputs. Counted:
interruptions, runs that said they were incomplete, runs that ended before their
interruption (identical), wrong "ok"s (asserted 0), inconsistent states (asserted 0).

The quick variant (default suite, about 20 s) makes 12 interruptions, its draws
derandomised; the slow one 108 (about 2.5 minutes on 2 cores), printing its seed
(ROLLCAN_CRASH_SEED=N draws them again; ROLLCAN_CRASH_TRIALS=N makes N trials of each
target instead of 26, for a longer search). The moments a signal lands are the machine's, so
no run is exactly repeated.
"""

from __future__ import annotations

import json
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hypothesis import Phase, example, given, seed, settings
from hypothesis import strategies as st

import rollcan
from rollcan.sim.scenarios import write_scenario

SOURCE = str(Path(rollcan.__file__).parents[1])
VOLATILE = {"wall_seconds", "times_real_time"}
"""summary.json's wall-clock figures: the only bytes two complete runs differ by."""
SUMMARY = "summary.json"
MODES = ("SIGKILL", "SIGINT", "fsize")
STARTS = ("empty", "other config", "this config")
TIMEOUT = 120.0


@dataclass
class Target:
    """One way to run replay (one log, or the fleet) and what its complete runs write."""

    name: str
    args: list[str]
    reference: dict[str, dict[str, object]] = field(default_factory=dict)
    """Config ("A" this one, "B" the other) -> relative path -> normalised content."""
    outputs: dict[str, Path] = field(default_factory=dict)
    """Config -> a folder holding its complete run (copied to start a trial)."""
    window: float = 0.0
    """s from a run's first change of OUT to its end (the span interruptions fall in)."""
    largest: int = 0
    """Bytes of the largest output (the span of the random file-size limits)."""
    other: Path = Path()
    """The other config's file ("B")."""

    def argv(self, out: Path, config: str) -> list[str]:
        extra = ["--config", str(self.other)] if config == "B" else []
        return [sys.executable, "-m", "rollcan", "-q", "replay", *self.args, "-o", str(out), *extra]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([SOURCE, os.environ.get("PYTHONPATH", "")])}


def _normal(path: Path) -> object:
    """A file's content as compared: bytes, or parsed JSON without wall-clock times."""
    data = path.read_bytes()
    if path.suffix != ".json":
        return data
    try:
        parsed = json.loads(data)
    except ValueError:
        return data  # a part of a JSON file: never equal to a whole one
    if isinstance(parsed, dict):
        parsed = {k: v for k, v in parsed.items() if k not in VOLATILE}
        if isinstance(parsed.get("outputs"), dict):  # an entry: summary.json's size
            # varies with the digits of its wall-clock times (checked against the file)
            parsed["outputs"] = {k: v for k, v in parsed["outputs"].items() if k != SUMMARY}
    return parsed


def _entry_sizes_hold(out: Path, folder: str) -> bool:
    """A fleet-entry.json's output sizes are its folder's files' (the resume's check)."""
    entry = json.loads((out / folder / "fleet-entry.json").read_text())
    try:
        return all((out / folder / n).stat().st_size == b for n, b in entry["outputs"].items())
    except FileNotFoundError:
        return False


def snapshot(out: Path) -> dict[str, object]:
    """Every file of OUT under a final name (hidden ones are temporaries and the lock)."""
    found: dict[str, object] = {}
    if not out.is_dir():
        return found
    for root, dirs, files in os.walk(out):
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        for name in files:
            if not name.startswith("."):
                path = Path(root, name)
                found[str(path.relative_to(out))] = _normal(path)
    return found


def _listing(out: Path) -> frozenset[str]:
    try:
        return frozenset(os.listdir(out))
    except FileNotFoundError:
        return frozenset({"<none>"})


def _group_gone(pgid: int, timeout: float = 10.0) -> bool:
    """True once no process of group `pgid` is left (a killed fleet's workers too)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.01)
    return False


@dataclass
class Run:
    code: int
    stderr: str
    hung: bool = False
    span: float = 0.0
    """s from the first change of OUT to the end."""


def run(
    argv: list[str], out: Path, mode: str | None = None, at: float = 0.0, fsize: int = 0
) -> Run:
    """`argv` in a session of its own; `mode` SIGKILL/SIGINT: sent to the whole group `at`
    s after OUT first changes; `fsize`: its RLIMIT_FSIZE, in bytes."""

    def limit() -> None:
        if mode == "fsize":
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    before = _listing(out)
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(
            argv, env=_env(), stdout=subprocess.DEVNULL, stderr=err, text=True,
            preexec_fn=limit, start_new_session=True,
        )  # fmt: skip
        changed = None
        while proc.poll() is None and changed is None:
            if _listing(out) != before:
                changed = time.monotonic()
            else:
                time.sleep(0.002)
        if changed is None:
            changed = time.monotonic()
        hung = False
        if mode in ("SIGKILL", "SIGINT"):
            deadline = changed + at
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(min(0.002, max(0.0, deadline - time.monotonic())))
            if proc.poll() is None:
                os.killpg(proc.pid, getattr(signal, mode))
        try:
            code = proc.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:  # a run that does not end on SIGINT: a finding
            hung = True
            os.killpg(proc.pid, signal.SIGKILL)
            code = proc.wait()
        span = time.monotonic() - changed
        assert _group_gone(proc.pid), "a process of the run outlived it"
        err.seek(0)
        return Run(code, err.read(), hung, span)


# --- what a state of OUT may be ----------------------------------------------------------


def _labels(target: Target, rel: str, content: object) -> set[str]:
    """The configs whose complete run writes `content` at `rel`."""
    return {c for c, files in target.reference.items() if files.get(rel, None) == content}


def _set_label(target: Target, snap: dict, folder: str, names: list[str]) -> set[str]:
    """The configs whose complete set `names` (in `folder`) all of them are."""
    labels = {"A", "B"}
    for name in names:
        rel = str(Path(folder, name)) if folder else name
        if rel not in snap:
            return set()
        labels &= _labels(target, rel, snap[rel])
    return labels


def problems(target: Target, out: Path, snap: dict[str, object]) -> list[str]:
    """What is wrong with OUT's state after an interruption (see the module docstring)."""
    found = []
    for rel, content in snap.items():
        if Path(rel).name in {"fleet.json", "fleet.md", "fleet.parquet", "episodes.parquet"}:
            continue  # a fleet that ended with failed logs writes new ones: below
        if not _labels(target, rel, content):
            found.append(f"{rel}: a file no complete run writes (a part, or a mix)")
    folders = sorted({str(Path(rel).parent) for rel in snap if "/" in rel} | {""})
    trio = ["estimates.csv", "output.log", "summary.json"]
    complete: dict[str, set[str]] = {}
    for folder in folders if target.name == "fleet" else [""]:
        if target.name == "fleet" and not folder:
            continue
        join = (lambda n, f=folder: str(Path(f, n))) if folder else (lambda n: n)
        if join("summary.json") in snap and not _set_label(target, snap, folder, trio):
            found.append(f"{join('summary.json')}: beside a set it does not describe")
        if target.name == "fleet":
            names = [*trio, "fleet-entry.json"]
            complete[folder] = _set_label(target, snap, folder, names)
            if join("fleet-entry.json") in snap and not (
                complete[folder] and _entry_sizes_hold(out, folder)
            ):
                found.append(f"{join('fleet-entry.json')}: beside a set it does not describe")
    if target.name == "fleet" and "fleet.json" in snap:
        whole = _labels(target, "fleet.json", snap["fleet.json"])
        tables = ["fleet.md", "fleet.parquet", "episodes.parquet"]
        if whole:
            label = next(iter(whole))
            if not all(label in complete.get(f, set()) for f in _fleet_folders(target)):
                found.append(f"fleet.json of config {label} beside logs that are not its")
            if not whole & _set_label(target, snap, "", tables):
                found.append("fleet.json beside tables of another run")
        else:
            summary = snap["fleet.json"]
            statuses = [e["status"] for e in summary["logs"]] if isinstance(summary, dict) else []
            if not statuses or all(s == "ok" for s in statuses):
                found.append("a fleet.json no complete run writes that calls every log ok")
            for entry in summary["logs"] if isinstance(summary, dict) else []:
                if entry["status"] == "ok" and "A" not in complete.get(entry["name"], set()):
                    found.append(f"{entry['name']}: ok in fleet.json with other outputs")
            if not all(t in snap for t in tables):
                found.append("fleet.json without its tables")
    return found


def _fleet_folders(target: Target) -> list[str]:
    return sorted({str(Path(rel).parent) for rel in target.reference["A"] if "/" in rel})


# --- the fixtures: tiny logs, the complete runs -------------------------------------------


@pytest.fixture(scope="session")
def targets(tmp_path_factory, plant_run) -> dict[str, Target]:
    """The rollover scenario (1.6 s of log, 551 frames) with three noise seeds: one log
    alone, and the three as a fleet on 2 workers; each run complete once per config."""
    root = tmp_path_factory.mktemp("crash")
    logs = []
    for k in range(3):
        log = write_scenario(plant_run("rollover"), root / f"sim{k}", seed=k).log
        logs.append(log.rename(root / f"r{k}.log"))
    other = root / "other.toml"
    other.write_text("rate_hz = 50.0\n")
    made = {
        "single": Target("single", [str(logs[0])], other=other),
        "fleet": Target("fleet", [*map(str, logs), "--workers", "2"], other=other),
    }
    for target in made.values():
        for config in ("A", "B"):
            out = root / f"{target.name}-{config}"
            done = run(target.argv(out, config), out)
            assert done.code == 0, done.stderr
            target.reference[config] = snapshot(out)
            target.outputs[config] = out
            if config == "A":
                target.window = done.span
                target.largest = max(p.stat().st_size for p in out.rglob("*") if p.is_file())
        assert target.reference["A"].keys() == target.reference["B"].keys()
        for rel in target.reference["A"]:
            if Path(rel).suffix in (".csv", ".log"):
                assert target.reference["A"][rel] != target.reference["B"][rel], rel
    return made


# --- the trials --------------------------------------------------------------------------


def cuts(n: int) -> st.SearchStrategy:
    """`n` interruptions: (how, where in [0, 1.2] of the run's window or of the sizes)."""
    return st.lists(st.tuples(st.sampled_from(MODES), st.floats(0.0, 1.2)), min_size=n, max_size=n)


def trial(target: Target, start: str, plan: list[tuple[str, float]], counts: Counter) -> None:
    """OUT prepared as `start`, interrupted as `plan` says, then run to its end."""
    with tempfile.TemporaryDirectory(prefix="crash-", dir=target.outputs["A"].parent) as tmp:
        out = Path(tmp) / "out"
        if start != "empty":
            shutil.copytree(target.outputs["A" if start == "this config" else "B"], out)
        argv = target.argv(out, "A")
        for mode, where in plan:
            fsize = max(0, int(where * target.largest))
            done = run(argv, out, mode, at=where * target.window, fsize=fsize)
            counts["interruptions"] += 1
            counts[f"interruptions by {mode}"] += 1
            snap = snapshot(out)
            trouble = problems(target, out, snap)
            if done.hung:
                trouble.append(f"{mode}: the run did not end within {TIMEOUT:g} s")
            if done.code == 0:
                if snap == target.reference["A"]:
                    counts["ended before the interruption, identical"] += 1
                else:
                    counts["wrong ok"] += 1
                    trouble.append("status 0 with outputs of another run")
            else:
                counts["said incomplete"] += 1
            if trouble:
                counts["inconsistent states"] += 1
                pytest.fail(
                    f"{target.name}, {start}, {mode} at {where:.3f}: {trouble}\n{done.stderr}"
                )
        final = run(argv, out)
        counts["final runs"] += 1
        assert final.code == 0, f"the run after the interruptions failed: {final.stderr}"
        if snapshot(out) != target.reference["A"]:
            counts["wrong ok"] += 1
            pytest.fail(f"{target.name}, {start}, {plan}: status 0 with outputs of another run")
        counts["final runs identical"] += 1
        # A SIGKILL leaves its temporary folder (hidden, never read, never a final name).
        counts["temporary folders left"] += sum(1 for _ in out.rglob(".tmp-*"))


TRIALS = int(os.environ.get("ROLLCAN_CRASH_TRIALS", "26"))
"""Trials of two interruptions on each of the two targets in the slow variant."""


def _report(capsys, label: str, counts: Counter, began: float) -> None:
    with capsys.disabled():
        shown = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))
        print(f"\n{label}: {shown}; {time.monotonic() - began:.0f} s")


def _check(counts: Counter, least: int) -> None:
    assert counts["interruptions"] >= least
    assert counts["wrong ok"] == 0 and counts["inconsistent states"] == 0
    said = counts["said incomplete"] + counts["ended before the interruption, identical"]
    assert said == counts["interruptions"]


def _trials(target: Target, counts: Counter, examples: int, chosen: int | None = None, *explicit):
    """The property: `examples` trials of 2 interruptions each on `target` (and the
    `explicit` ones first: (start, plan))."""

    @settings(
        max_examples=examples,
        phases=[Phase.explicit, Phase.generate],
        derandomize=chosen is None,
    )
    @given(st.sampled_from(STARTS), cuts(2))
    def trials(start: str, plan: list[tuple[str, float]]) -> None:
        trial(target, start, plan, counts)

    for start, plan in explicit:
        trials = example(start, plan)(trials)
    return trials if chosen is None else seed(chosen)(trials)


def test_interrupted_replays_leave_whole_outputs_or_say_so(targets, capsys) -> None:
    """Quick: 3 trials of 2 interruptions for one log and for the fleet (derandomised)."""
    counts: Counter = Counter()
    began = time.monotonic()
    every_way = [("other config", [("SIGINT", 0.5), ("fsize", 0.4)])]  # with the draws
    for name in ("single", "fleet"):
        _trials(targets[name], counts, 2, None, *every_way)()
    _report(capsys, "crash consistency (quick, derandomised)", counts, began)
    _check(counts, 12)


@pytest.mark.slow  # about 100 interruptions: minutes
def test_hundreds_of_interruptions_leave_whole_outputs_or_say_so(targets, capsys) -> None:
    counts: Counter = Counter()
    began = time.monotonic()
    chosen = int(os.environ.get("ROLLCAN_CRASH_SEED", random.randrange(2**32)))
    with capsys.disabled():
        print(f"\ncrash consistency: seed {chosen} (ROLLCAN_CRASH_SEED={chosen} draws them again)")
    for name in ("single", "fleet"):
        _trials(targets[name], counts, TRIALS, chosen)()
    _report(capsys, f"crash consistency (seed {chosen})", counts, began)
    _check(counts, 4 * TRIALS)
