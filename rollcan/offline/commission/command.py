"""`rollcan commission`'s work behind the command line: run, format, write.

Exit status: 0 when the mapping is consistent with the drive, 1 when a problem was found
(the corrected config written with `-o`), 2 on bad usage (the CLI's, or a config or log
that cannot be read, or an output that is one of the inputs).
"""

from __future__ import annotations

import json
from pathlib import Path

from rollcan.files import write_atomic
from rollcan.gateway.config import load_config
from rollcan.offline.commission.analysis import Report, commission
from rollcan.offline.commission.findings import Status
from rollcan.offline.commission.fix import fixed_text
from rollcan.offline.replay import refuse_inputs

_ORDER = {Status.PROBLEM: 0, Status.NO_EXCITATION: 1, Status.MISSING: 2, Status.OK: 3}


def format_report(report: Report) -> str:
    """The findings as text: problems first, then what the drive could not tell, then the
    checks that passed, each with its evidence and confidence."""
    lines = [
        f"commission {report.log} with {report.config} ({report.vehicle}), "
        f"{report.duration:.1f} s of log",
    ]
    for f in sorted(report.findings, key=lambda f: _ORDER[f.status]):
        conf = f" [{f.confidence}]" if f.confidence else ""
        lines.append(f"  {f.status!s:<21} {f.message}{conf}")
    n = len(report.problems)
    lines.append("consistent: no problem found" if not n else f"{n} problem(s) found")
    return "\n".join(lines)


def run(
    log: str,
    config_path: str | None,
    output: Path | None = None,
    as_json: bool = False,
    plot_dir: Path | None = None,
) -> tuple[int, str]:
    """Commission `log` with the config at `config_path` (None: the defaults); returns
    (exit status, text to print)."""
    if not Path(log).is_file():
        raise FileNotFoundError(f"no such log file: {log}")
    config = load_config(config_path)
    if output is not None:
        inputs = [Path(log), config.dbc]
        if config_path is not None:
            inputs.append(Path(config_path))
        refuse_inputs([output], inputs)
    report = commission(log, config)
    written = None
    if output is not None and (report.corrections or report.renames):
        text = Path(config_path).read_text(encoding="utf-8") if config_path else ""
        base = Path(config_path).parent if config_path else Path.cwd()
        write_atomic(output, fixed_text(text, report, config, base))
        written = str(output)
    plots: list[str] = []
    if plot_dir is not None:
        from rollcan.offline.commission.plots import plot_report

        plots = [str(p) for p in plot_report(log, config, plot_dir)]
    status = 0 if report.consistent else 1
    if as_json:
        return status, json.dumps(
            {**report.as_dict(), "written": written, "plots": plots}, indent=2
        )
    text = format_report(report)
    if output is not None:
        text += f"\nwrote {written}" if written else f"\n{output}: not written (nothing to change)"
    for p in plots:
        text += f"\nwrote {p}"
    return status, text
