"""The benchmark's bus: a vehicle DBC with unrelated traffic, and a one-hour candump log of it.

The mapped messages of dbc/rollcan.dbc run at their DBC rates (STEERING, IMU_YAW_ACCEL,
IMU_ROLL 100 Hz, WHEEL_SPEEDS 50 Hz) with valid alive counters and CRCs; 35 unrelated
messages (three extended IDs among them) fill the bus to about 2,000 frames/s. The signals
are synthesised smooth functions of time (a weaving drive at 16..28 m/s), packed into
payloads with numpy, so an hour of bus is generated in seconds; only the writing goes
through python-can's `can.Logger`, once, into a cache under out/.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import can
import cantools
import numpy as np
from cantools.database.can import Database

from rollcan.gateway.config import project_dbc_path
from rollcan.gateway.e2e import CRC_ALGORITHMS, TableCrc8

CHANNEL = "can0"
LOG_VERSION = 1  # bump when the generated traffic changes: the cache key includes it

# Unrelated messages: (count, rate Hz). 10 x 100 + 10 x 50 + 15 x 10 = 1,650 frames/s.
UNRELATED_GROUPS = ((10, 100.0), (10, 50.0), (15, 10.0))
EXTENDED_EVERY = 12  # every 12th unrelated message has a 29-bit ID
MAPPED_RATES = {"STEERING": 100.0, "WHEEL_SPEEDS": 50.0, "IMU_YAW_ACCEL": 100.0, "IMU_ROLL": 100.0}


@dataclass(frozen=True)
class Unrelated:
    """One unrelated message: name, frame ID, 29-bit or not, rate in Hz."""

    name: str
    frame_id: int
    extended: bool
    rate: float


def unrelated_messages() -> list[Unrelated]:
    """The unrelated traffic, IDs chosen clear of the project DBC's."""
    out = []
    k = 0
    for count, rate in UNRELATED_GROUPS:
        for _ in range(count):
            extended = k % EXTENDED_EVERY == EXTENDED_EVERY - 1
            frame_id = 0x18FF0000 + k if extended else 0x500 + 0x8 * k  # clear of 0x0C2..0x3A2
            out.append(Unrelated(f"OTHER_{k:02d}", frame_id, extended, rate))
            k += 1
    return out


def bench_dbc_text() -> str:
    """dbc/rollcan.dbc plus the unrelated messages, each 8 bytes of four 16-bit signals."""
    base = project_dbc_path().read_text()
    blocks = []
    for m in unrelated_messages():
        dbc_id = m.frame_id | 0x80000000 if m.extended else m.frame_id
        lines = [f"BO_ {dbc_id} {m.name}: 8 VEHICLE"]
        for s in range(4):
            lines.append(
                f' SG_ {m.name}_S{s} : {16 * s}|16@1- (0.01,0) [-327.68|327.67] "" ROLLCAN'
            )
        blocks.append("\n".join(lines))
    head, sep, tail = base.partition("\nCM_ ")
    return head.rstrip() + "\n\n" + "\n\n".join(blocks) + "\n\n" + sep.lstrip("\n") + tail


def bench_database(cache_dir: Path) -> tuple[Path, Database]:
    """The bench DBC written under `cache_dir`, and loaded."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / "bench-vehicle.dbc"
    text = bench_dbc_text()
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path, cantools.database.load_file(str(path), strict=True)


_J1850 = CRC_ALGORITHMS["crc8_sae_j1850"]
assert isinstance(_J1850, TableCrc8)


def crc8_sae_j1850_rows(rows: np.ndarray) -> np.ndarray:
    """CRC-8 SAE J1850 of every row of uint8 `rows`: rollcan's table CRC in its block form
    (rollcan.gateway.e2e.TableCrc8.skipping_block); tests/equivalence checks it against
    crccheck's."""
    return _J1850.skipping_block(rows, -1, None).astype(np.uint8)


def pack_little_endian(message, raw: dict[str, np.ndarray], n: int) -> np.ndarray:
    """(n, length) uint8 payloads of `message` from raw integer signal values (Intel order).

    Signals absent from `raw` are 0. Only little-endian signals (all of the bench DBC's).
    """
    word = np.zeros(n, dtype=np.uint64)
    for sig in message.signals:
        if sig.name not in raw:
            continue
        if sig.byte_order != "little_endian":
            raise ValueError(f"{message.name}.{sig.name}: only little-endian signals")
        mask = np.uint64((1 << sig.length) - 1)
        value = raw[sig.name].astype(np.int64).astype(np.uint64) & mask
        word |= value << np.uint64(sig.start)
    return word.view(np.uint8).reshape(n, 8)[:, : message.length].copy()


def _raw(sig, physical: np.ndarray) -> np.ndarray:
    clipped = np.clip(physical, float(sig.minimum), float(sig.maximum))
    return np.round((clipped - sig.offset) / sig.scale).astype(np.int64)


def _drive(t: np.ndarray) -> dict[str, np.ndarray]:
    """A smooth weaving drive: SI signals at times `t` (s), consistent with each other."""
    vx = 22.0 + 6.0 * np.sin(2 * math.pi * t / 300.0)
    dvx = 6.0 * 2 * math.pi / 300.0 * np.cos(2 * math.pi * t / 300.0)
    hw_deg = 30.0 * np.sin(2 * math.pi * t / 9.0) + 10.0 * np.sin(2 * math.pi * t / 2.3)
    delta = np.radians(hw_deg) / 16.0
    r = vx * delta / (2.7 * (1.0 + 0.002 * vx * vx))  # understeering bicycle model
    ay = vx * r
    phi = np.radians(0.5) * ay  # 0.5 deg per m/s^2 roll gradient
    p = np.gradient(phi, t) if t.size > 1 else np.zeros_like(t)
    return {
        "hw_deg": hw_deg,
        "vx": vx,
        "ax": dvx,
        "r": r,
        "ay_m": ay + 9.81 * np.sin(phi),
        "p": p,
    }


def mapped_payloads(db: Database, name: str, t: np.ndarray, counter0: int) -> np.ndarray:
    """Payloads of mapped message `name` at times `t`: values, valid bits, counter, CRC."""
    msg = db.get_message_by_name(name)
    d = _drive(t)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    noise = rng.standard_normal(t.size)
    sig = msg.get_signal_by_name
    raw: dict[str, np.ndarray] = {}
    if name == "STEERING":
        raw["SteeringWheelAngle"] = _raw(sig("SteeringWheelAngle"), d["hw_deg"] + 0.05 * noise)
        raw["SteeringAngleValid"] = np.ones(t.size, dtype=np.int64)
    elif name == "WHEEL_SPEEDS":
        half_track = 0.787
        for corner, side in (("FL", -1), ("FR", 1), ("RL", -1), ("RR", 1)):
            v = (d["vx"] + side * half_track * d["r"]) * 3.6
            raw[f"WheelSpeed{corner}"] = _raw(sig(f"WheelSpeed{corner}"), v + 0.05 * noise)
    elif name == "IMU_YAW_ACCEL":
        raw["YawRate"] = _raw(sig("YawRate"), np.degrees(d["r"]) + 0.2 * noise)
        raw["LatAccel"] = _raw(sig("LatAccel"), d["ay_m"] + 0.08 * noise)
        raw["LongAccel"] = _raw(sig("LongAccel"), d["ax"] + 0.05 * noise)
        for v in ("YawRateValid", "LatAccelValid", "LongAccelValid"):
            raw[v] = np.ones(t.size, dtype=np.int64)
    elif name == "IMU_ROLL":
        raw["RollRate"] = _raw(sig("RollRate"), np.degrees(d["p"]) + 0.2 * noise)
        raw["RollRateValid"] = np.ones(t.size, dtype=np.int64)
    else:
        raise ValueError(f"not a mapped message: {name}")
    raw[f"{name}_COUNTER"] = (counter0 + np.arange(t.size)) % 16
    rows = pack_little_endian(msg, raw, t.size)
    # The CRC covers every byte but byte 0 (the CRC itself), then the data ID byte.
    covered = np.concatenate(
        [rows[:, 1:], np.full((t.size, 1), msg.frame_id & 0xFF, dtype=np.uint8)], axis=1
    )
    rows[:, 0] = crc8_sae_j1850_rows(covered)
    return rows


@dataclass
class Traffic:
    """All frames of a bus, sorted by time: stamps (s), IDs, extended flags, payloads."""

    t: np.ndarray
    frame_id: np.ndarray
    extended: np.ndarray
    dlc: np.ndarray
    data: np.ndarray  # (n, 8) uint8, only the first dlc bytes count
    mapped: np.ndarray  # bool: a frame of a mapped message

    def __len__(self) -> int:
        return int(self.t.size)


def _times(rate: float, seconds: float, phase: float, rng: np.random.Generator) -> np.ndarray:
    n = int(seconds * rate)
    jitter = rng.uniform(-2e-4, 2e-4, n)  # +-0.2 ms of transmit jitter
    return np.arange(n) / rate + phase + jitter


def make_traffic(db: Database, seconds: float, rate_scale: float = 1.0, seed: int = 7) -> Traffic:
    """`seconds` of bus: mapped messages at their rates, unrelated ones `rate_scale` x theirs."""
    rng = np.random.default_rng(seed)
    parts: list[tuple[np.ndarray, int, bool, int, np.ndarray, bool]] = []
    for name, rate in MAPPED_RATES.items():
        msg = db.get_message_by_name(name)
        t = _times(rate, seconds, rng.uniform(0.0, 1.0 / rate), rng)
        t = np.maximum(t, 0.0)
        parts.append((t, msg.frame_id, False, msg.length, mapped_payloads(db, name, t, 0), True))
    for m in unrelated_messages():
        rate = m.rate * rate_scale
        t = np.maximum(_times(rate, seconds, rng.uniform(0.0, 1.0 / rate), rng), 0.0)
        # Slowly varying 16-bit values, like real sensor and status signals.
        walk = np.cumsum(rng.integers(-3, 4, size=(t.size, 4)), axis=0) % 65536
        data = walk.astype("<u2").view(np.uint8).reshape(t.size, 8)
        parts.append((t, m.frame_id, m.extended, 8, data, False))
    t = np.concatenate([p[0] for p in parts])
    order = np.argsort(t, kind="stable")
    data = np.zeros((t.size, 8), dtype=np.uint8)
    start = 0
    for p in parts:
        data[start : start + p[0].size, : p[4].shape[1]] = p[4]
        start += p[0].size
    return Traffic(
        t=t[order],
        frame_id=np.concatenate([np.full(p[0].size, p[1]) for p in parts])[order],
        extended=np.concatenate([np.full(p[0].size, p[2]) for p in parts])[order],
        dlc=np.concatenate([np.full(p[0].size, p[3]) for p in parts])[order],
        data=data[order],
        mapped=np.concatenate([np.full(p[0].size, p[5]) for p in parts])[order],
    )


def messages(traffic: Traffic, t0: float = 1.7e9) -> list[can.Message]:
    """The traffic as python-can messages, stamped from `t0` (s, a plausible epoch time)."""
    out = []
    for t, fid, ext, dlc, row in zip(
        (traffic.t + t0).tolist(),
        traffic.frame_id.tolist(),
        traffic.extended.tolist(),
        traffic.dlc.tolist(),
        traffic.data,
        strict=True,
    ):
        out.append(
            can.Message(
                timestamp=t,
                arbitration_id=fid,
                is_extended_id=ext,
                dlc=dlc,
                data=row[:dlc].tobytes(),
                channel=CHANNEL,
            )
        )
    return out


def write_log(path: Path, traffic: Traffic, t0: float = 1.7e9, chunk: int = 200_000) -> None:
    """Write `traffic` as a candump -L .log with python-can's `can.Logger`."""
    tmp = path.with_suffix(".tmp.log")
    with can.Logger(tmp) as writer:
        for start in range(0, len(traffic), chunk):
            part = Traffic(
                *(a[start : start + chunk] for a in (traffic.t, traffic.frame_id)),
                traffic.extended[start : start + chunk],
                traffic.dlc[start : start + chunk],
                traffic.data[start : start + chunk],
                traffic.mapped[start : start + chunk],
            )
            for msg in messages(part, t0):
                writer.on_message_received(msg)
    tmp.replace(path)


def one_hour_log(cache_dir: Path, seconds: float = 3600.0) -> tuple[Path, Traffic]:
    """The cached log of `seconds` of the bench bus (written on first use), and its traffic."""
    dbc, db = bench_database(cache_dir)
    traffic = make_traffic(db, seconds)
    # The DBC is part of the key: a changed message layout must not replay an old log.
    key = zlib.crc32(dbc.read_bytes())
    path = cache_dir / f"bus-{int(seconds)}s-v{LOG_VERSION}-{key:08x}.log"
    if not path.exists():
        write_log(path, traffic)
    return path, traffic
