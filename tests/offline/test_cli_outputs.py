"""What replay, evaluate and check-config write: the output log as sent on the input's
channel in the chosen format under the name printed, and JSON for scripts."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import can
import pytest

from rollcan.cli import main
from rollcan.gateway.config import default_config
from rollcan.offline.evaluate import DEFAULT_SKIP, evaluate
from tests.gateway.scenario import left_turn, synthesise

OUTPUT_IDS = {928, 929, 930}  # ROLLCAN_STATE, ROLLCAN_WARNING, ROLLCAN_ROAD


@pytest.fixture(scope="module")
def turn_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five seconds of a left turn on the project DBC, recorded on channel can1."""
    path = tmp_path_factory.mktemp("turn") / "turn.log"
    with can.Logger(path) as writer:
        for msg in synthesise(default_config(), left_turn, 5.0):
            msg.channel = "can1"
            writer.on_message_received(msg)
    return path


def _replay(capsys, *argv: str) -> tuple[int, str, dict]:
    status = main(["-q", "replay", *argv])
    out = capsys.readouterr().out
    out_dir = Path(argv[argv.index("-o") + 1])
    summary = json.loads((out_dir / "summary.json").read_text())
    summary["output_log"] = out_dir / summary["output_log"]  # beside summary.json
    return status, out, summary


def test_the_output_log_is_sent_on_the_inputs_channel(turn_log, tmp_path, capsys) -> None:
    status, out, summary = _replay(capsys, str(turn_log), "-o", str(tmp_path / "r"))
    assert status == 0
    written = summary["output_log"]
    assert written == tmp_path / "r" / "output.log" and str(written) in out
    lines = written.read_text().splitlines()
    assert len(lines) == summary["frames_written"] > 0
    assert all(" can1 " in line and line.endswith(" T") for line in lines)  # sent, can1
    assert str(tmp_path / "r" / "estimates.csv") in out


@pytest.mark.parametrize("fmt", ["asc", "blf", "csv", "trc", "log.gz"])
def test_output_format_is_the_one_asked_for(turn_log, tmp_path, capsys, fmt) -> None:
    status, out, summary = _replay(
        capsys, str(turn_log), "-o", str(tmp_path / "r"), "--output-format", fmt
    )
    assert status == 0
    written = summary["output_log"]
    assert written.name == f"output.{fmt}" and written.is_file() and str(written) in out
    frames = list(can.LogReader(written))
    assert len(frames) == summary["frames_written"]
    assert {f.arbitration_id for f in frames} == OUTPUT_IDS
    if fmt in ("asc", "blf", "trc"):  # the formats that record the direction
        assert not any(f.is_rx for f in frames)


def test_a_compressed_log_gives_the_output_it_names(turn_log, tmp_path, capsys) -> None:
    gz = tmp_path / "turn.log.gz"
    with turn_log.open("rb") as src, gzip.open(gz, "wb") as dst:
        shutil.copyfileobj(src, dst)
    status, out, summary = _replay(capsys, str(gz), "-o", str(tmp_path / "r"))
    assert status == 0
    assert summary["output_log"] == tmp_path / "r" / "output.log.gz"
    assert f"{tmp_path / 'r' / 'output.log.gz'}," in out
    assert len(list(can.LogReader(summary["output_log"]))) == summary["frames_written"]


def test_an_unknown_output_format_is_refused(turn_log, tmp_path, capsys) -> None:
    assert main(["replay", str(turn_log), "-o", str(tmp_path), "--output-format", "xls"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: output format 'xls': one of") and "blf" in err


def test_check_config_json_is_the_resolved_config(capsys) -> None:
    assert main(["check-config", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    config = default_config()
    assert data["dbc"] == str(config.dbc) and data["rate_hz"] == config.rate_hz
    assert [m["name"] for m in data["inputs"]] == [m.name for m in config.inputs]
    assert data["bus"]["interface"] == config.bus.interface
    assert data["vehicle"]["name"] == config.vehicle.name


def test_evaluate_json_is_the_evaluation(tmp_path, capsys) -> None:
    scenarios = pytest.importorskip("rollcan.sim.scenarios", reason="needs rollcan[sim]")
    files = scenarios.generate("straight", tmp_path / "sim")
    assert main(["-q", "replay", str(files.log), "-o", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(tmp_path / "r"), str(files.truth), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    result = evaluate(tmp_path / "r" / "estimates.csv", files.truth, skip=1.0)
    assert data["scenario"] == "straight" and data["skip"] == 1.0
    assert [e["estimate"] for e in data["errors"]] == [e.estimate for e in result.errors]
    assert [e["rms"] for e in data["errors"]] == [e.rms for e in result.errors]
    assert data["warning"]["max_level"] == result.warning.max_level


def test_evaluate_reads_every_estimates_format_and_says_what_it_left_out(tmp_path, capsys):
    """A replay written with --estimates parquet (a fleet's, say) evaluates as its CSV twin
    does; the default skip (1 s, the demo's too) is in the help and in the output."""
    scenarios = pytest.importorskip("rollcan.sim.scenarios", reason="needs rollcan[sim]")
    pytest.importorskip("pyarrow", reason="needs rollcan[fleet]")
    files = scenarios.generate("straight", tmp_path / "sim")
    figures = {}
    for kind in ("csv", "parquet"):
        out = tmp_path / kind
        assert main(["-q", "replay", str(files.log), "-o", str(out), "--estimates", kind]) == 0
        assert (out / f"estimates.{kind}").is_file()
        capsys.readouterr()
        assert main(["evaluate", str(out), str(files.truth), "--json"]) == 0
        figures[kind] = json.loads(capsys.readouterr().out)
    assert figures["parquet"] == figures["csv"]
    assert figures["csv"]["skip"] == DEFAULT_SKIP == 1.0
    assert main(["evaluate", str(tmp_path / "parquet"), str(files.truth)]) == 0
    assert "(the first 1 s left out)" in capsys.readouterr().out
    assert main(["evaluate", str(tmp_path / "parquet"), str(files.truth), "--skip", "2.5"]) == 0
    assert "(the first 2.5 s left out)" in capsys.readouterr().out
    (tmp_path / "parquet" / "estimates.parquet").unlink()
    assert main(["evaluate", str(tmp_path / "parquet"), str(files.truth)]) == 2
    assert "no estimates.csv or estimates.parquet" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    assert "default: 1," in " ".join(capsys.readouterr().out.split())
