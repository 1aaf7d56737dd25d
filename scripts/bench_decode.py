"""Section 2: frames/s through rollcan's codec and signal store vs cantools' decode_message.

The same 60 s of the bench bus (about 2,000 frames/s, 17.5 % of them mapped) goes through
`Gateway.on_frame` (ID lookup, DLC, CRC, counter, decode, range and valid checks, store)
and through `Database.decode_message` of the bench DBC, which knows every ID; and the
mapped frames through rollcan's codec alone (`InputDecoder.signal_values`: the values of
the signals the mapping uses, no checks), against cantools' decode of the same frames.
"""

from __future__ import annotations

import time
from pathlib import Path

import bench_log
from bench_common import Figure

from rollcan.gateway.config import load_config
from rollcan.gateway.step import Gateway


def _rate(fn, frames: list, repeats: int, prepare=None) -> list[float]:
    """frames/s of `fn(frames)`; `prepare()`, untimed, makes what each run needs (passed
    to fn as its second argument)."""
    runs = []
    for _ in range(repeats):
        ready = prepare() if prepare is not None else None
        start = time.perf_counter()
        if prepare is None:
            fn(frames)
        else:
            fn(frames, ready)
        runs.append(len(frames) / (time.perf_counter() - start))
    return runs


def run(cache_dir: Path, seconds: float = 60.0, repeats: int = 5) -> list[Figure]:
    """Decode figures in frames/s: all traffic, and the mapped frames alone."""
    _, db = bench_log.bench_database(cache_dir)
    traffic = bench_log.make_traffic(db, seconds)
    frames = bench_log.messages(traffic)
    mapped = [m for m, is_mapped in zip(frames, traffic.mapped.tolist(), strict=True) if is_mapped]
    config = load_config(None)

    def fresh() -> Gateway:
        # Fresh counters each run (no counter rejects); built outside the timing: building
        # a Gateway (DBCs, estimator bank) is not decoding.
        return Gateway(config)

    def rollcan(batch: list, gw: Gateway) -> None:
        on_frame = gw.on_frame
        for msg in batch:
            on_frame(msg, msg.timestamp)
        if gw.counts.total_rejected() or gw.counts.decoded != len(mapped):
            raise RuntimeError(f"bench traffic was rejected: {gw.counts}")

    def rollcan_mapped(batch: list, gw: Gateway) -> None:
        on_frame = gw.on_frame
        for msg in batch:
            on_frame(msg, msg.timestamp)

    codec = Gateway(config).decoder.signal_values

    def rollcan_codec(batch: list) -> None:
        for msg in batch:
            codec(msg.arbitration_id, msg.is_extended_id, bytes(msg.data))

    def cantools_all(batch: list) -> None:
        decode = db.decode_message
        for msg in batch:
            decode(msg.arbitration_id, msg.data)

    out = [
        Figure("2 decode", "rollcan Gateway.on_frame, all frames", "frames/s", []),
        Figure("2 decode", "cantools decode_message, all frames", "frames/s", []),
        Figure("2 decode", "rollcan Gateway.on_frame, mapped frames only", "frames/s", []),
        Figure("2 decode", "cantools decode_message, mapped frames only", "frames/s", []),
        Figure("2 decode", "rollcan codec alone, mapped frames only", "frames/s", []),
    ]
    # Interleave the runs so that a change in machine load hits both sides alike.
    for _ in range(repeats):
        out[0].runs += _rate(rollcan, frames, 1, fresh)
        out[1].runs += _rate(cantools_all, frames, 1)
        out[2].runs += _rate(rollcan_mapped, mapped, 1, fresh)
        out[3].runs += _rate(cantools_all, mapped, 1)
        out[4].runs += _rate(rollcan_codec, mapped, 1)
    out[0].note = f"{len(frames):,} frames, {seconds:g} s of bus"
    out[0].extra["peer"] = out[1].median
    out[2].note = f"{len(mapped):,} frames (checks + decode + store)"
    out[2].extra["peer"] = out[3].median
    out[4].note = "the mapped signals' values only, no checks, counts or store"
    out[4].extra["peer"] = out[3].median
    return out


def main() -> None:
    """Print the decode figures, and us per frame (1e6 / frames/s), with the load average."""
    import argparse
    import os

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="s of bench bus")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    load = os.getloadavg()
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    cache = Path(__file__).resolve().parent.parent / "out" / "bench"
    for fig in run(cache, args.seconds, args.repeats):
        best = max(fig.runs)
        print(
            f"{fig.name}: median {1e6 / fig.median:.2f} us/frame, best {1e6 / best:.2f} "
            f"({fig.median:,.0f} frames/s over {len(fig.runs)} runs)"
        )
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
