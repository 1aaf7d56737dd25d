#!/usr/bin/env python3
"""python-can's udp_multicast on this host, as `rollcan run` uses it with no config.

1. Latency and loss between two processes: a sender sends frames at RATE/s (its send time
   in the payload) to rollcan's default group with hop_limit 0; a receiver blocked in
   recv stamps each one: the kernel's receive stamp and the time recv returned, less the
   send time. CPU of each process from getrusage.
2. The daemon: `rollcan run --interface I` (no config) as a process for SECONDS, its CPU
   from /proc/<pid>/stat; idle on virtual and on udp_multicast (its own output frames come
   back to it there), and on udp_multicast with a simulated drive (`rollcan simulate
   straight`, 350 frames/s) played in real time from another process. The daemon's stop
   line gives what it received, decoded and rejected.
3. How many packets left on each network interface meanwhile (/sys/class/net/*/
   statistics/tx_packets): frames that reach the LAN would show there.

Run: .venv/bin/python scripts/bench_udp_multicast.py [--seconds 20] (prints JSON)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from rollcan.gateway.buslink import bus_kwargs
from rollcan.gateway.config import default_config

BUS = default_config().bus
ID = 0x321
TICKS = os.sysconf("SC_CLK_TCK")


def _bus() -> can.BusABC:
    return can.Bus(interface=BUS.interface, channel=BUS.channel, **bus_kwargs(BUS))


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def latency(rate: float, seconds: float) -> dict[str, float]:
    """One sender and one receiver process at `rate` frames/s for `seconds` s."""
    n = int(rate * seconds)
    ready_r, ready_w = os.pipe()
    result_r, result_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the receiver
        bus = _bus()
        os.write(ready_w, b"x")
        kernel, user = [], []
        c0 = _cpu()
        deadline = time.time() + seconds + 3.0
        while len(kernel) < n and time.time() < deadline:
            msg = bus.recv(0.5)
            if msg is None or msg.arbitration_id != ID:
                continue
            now = time.time()
            (sent,) = struct.unpack("<d", msg.data)
            kernel.append(msg.timestamp - sent)
            user.append(now - sent)
        cpu = _cpu() - c0
        bus.shutdown()
        k, u = np.array(kernel) * 1e6, np.array(user) * 1e6
        out = {
            "rate": rate,
            "sent": n,
            "received": len(k),
            "to_kernel_stamp_us_median": float(np.median(k)),
            "to_kernel_stamp_us_p99": float(np.percentile(k, 99)),
            "to_recv_us_median": float(np.median(u)),
            "to_recv_us_p99": float(np.percentile(u, 99)),
            "to_recv_us_max": float(u.max()),
            "receiver_cpu_percent": 100 * cpu / seconds,
        }
        os.write(result_w, json.dumps(out).encode())
        os._exit(0)
    os.read(ready_r, 1)
    bus = _bus()
    time.sleep(0.2)
    c0, t0 = _cpu(), time.monotonic()
    for i in range(n):
        delay = t0 + i / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        msg = can.Message(
            arbitration_id=ID, is_extended_id=False, data=struct.pack("<d", time.time())
        )
        bus.send(msg)
        if i % 100 == 0:
            while bus.recv(0) is not None:  # its own frames come back: keep its queue short
                pass
    cpu = _cpu() - c0
    bus.shutdown()
    os.waitpid(pid, 0)
    out = json.loads(os.read(result_r, 1 << 16))
    out["sender_cpu_percent"] = 100 * cpu / seconds
    return out


def _ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime, stime


def daemon(interface: str, seconds: float, log: Path | None, work: Path) -> dict[str, object]:
    """`rollcan run --interface` for `seconds` s; the drive `log` played meanwhile if given."""
    runtime = work / f"xdg-{interface}-{'play' if log else 'idle'}"
    runtime.mkdir(mode=0o700)
    env = {**os.environ, "XDG_RUNTIME_DIR": str(runtime)}
    cmd = [sys.executable, "-m", "rollcan", "run", "--interface", interface]
    proc = subprocess.Popen(cmd, env=env, cwd=work, stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)  # imports, then the bus opens
    t0, w0 = _ticks(proc.pid), time.monotonic()
    player = None
    if log is not None:
        player = subprocess.Popen([sys.executable, __file__, "--play", str(log)], cwd=work)
    time.sleep(seconds)
    cpu = (_ticks(proc.pid) - t0) / TICKS / (time.monotonic() - w0)
    if player is not None:
        player.wait(60)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(30)
    stop = next((line for line in err.splitlines() if "stopped after" in line), "")
    return {
        "interface": interface,
        "inputs": "simulated straight drive" if log else "none",
        "cpu_percent": 100 * cpu,
        "stop_line": stop.split(": ", 1)[-1],
    }


def play(log: str) -> None:
    """The drive in real time onto the default bus (from its own process)."""
    bus = _bus()
    for msg in can.MessageSync(can.LogReader(log)):
        bus.send(msg)
        while bus.recv(0) is not None:
            pass
    bus.shutdown()


def _tx_packets() -> dict[str, int]:
    return {
        p.parent.parent.name: int(p.read_text())
        for p in Path("/sys/class/net").glob("*/statistics/tx_packets")
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="per measurement (default: 20)")
    parser.add_argument("--play", metavar="LOG", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.play:
        play(args.play)
        return
    before = _tx_packets()
    results: dict[str, object] = {
        "load_average_start": os.getloadavg(),
        "latency": [latency(rate, min(args.seconds, 10.0)) for rate in (200.0, 1000.0, 2000.0)],
    }
    sent = sum(r["sent"] for r in results["latency"])  # type: ignore[index, union-attr]
    after = _tx_packets()
    results["tx_packets_during_latency"] = {k: after[k] - before.get(k, 0) for k in after}
    results["frames_sent_during_latency"] = sent
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        subprocess.run(
            [sys.executable, "-m", "rollcan", "-q", "simulate", "straight", "-o", str(work)],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        results["daemon"] = [
            daemon("virtual", args.seconds, None, work),
            daemon("udp_multicast", args.seconds, None, work),
            daemon("udp_multicast", args.seconds, work / "straight.log", work),
        ]
    results["load_average_end"] = os.getloadavg()
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
