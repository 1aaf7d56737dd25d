"""Decode named signals from a payload by shift and mask, as cantools would.

cantools' Message.decode does a lot of per-signal Python work a frame; the Unpacker reads
each signal's layout once and then int.from_bytes, shift, mask, raw * scale + offset
(cantools' own formula). tests/equivalence/test_input_unpacker.py checks the values equal
cantools' on random payloads. A multiplexed message's signals are read regardless of the
multiplexer value: the caller uses those of the frame's value only. `block` is the same
decode over the rows of an array of payloads (the columnar replay's form).
"""

from __future__ import annotations

import numpy as np
from cantools.database.can import Message

from rollcan.gateway.layout import lsb_shift


class Unpacker:
    """Decodes the named signals of one message from its payload, as cantools would.

    Values are raw * scale + offset with the raw read by shift and mask (two's complement
    for signed signals): cantools' conversions compute the same (decode_choices=False).
    Call only with a payload of the message's length.
    """

    def __init__(self, message: Message, names: list[str]) -> None:
        n = self.length = message.length
        self.big_endian = False
        fields = []
        for name in dict.fromkeys(names):
            signal = message.get_signal_by_name(name)
            big = signal.byte_order == "big_endian"
            self.big_endian |= big
            sign = 1 << (signal.length - 1) if signal.is_signed else 0
            mask = (1 << signal.length) - 1
            scale, offset = signal.conversion.scale, signal.conversion.offset
            fields.append((name, big, lsb_shift(signal, n), mask, sign, scale, offset))
        self.fields = tuple(fields)

    @staticmethod
    def problem(message: Message, names: list[str]) -> str | None:
        """Why an Unpacker cannot decode `names` of `message` (None: it can)."""
        if message.is_container:
            return "container message"
        for name in names:
            signal = message.get_signal_by_name(name)
            if signal.conversion.is_float:
                return f"{name}: IEEE float signal"
            shift = lsb_shift(signal, message.length)
            if signal.length < 1 or shift < 0 or shift + signal.length > 8 * message.length:
                return f"{name}: not inside the payload"
        return None

    def __call__(self, data: bytes) -> dict[str, int | float]:
        little = int.from_bytes(data, "little")
        big = int.from_bytes(data, "big") if self.big_endian else 0
        values = {}
        for name, is_big, shift, mask, sign, scale, offset in self.fields:
            raw = ((big if is_big else little) >> shift) & mask
            if raw & sign:
                raw -= sign << 1
            values[name] = raw * scale + offset
        return values

    def block(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """`__call__` over each row of the uint8 array `data` (frames x the message's
        length, at most 8 bytes): each signal's values as float64, raw * scale + offset.
        Exact where the raws and the conversion are exact in float64 (the columnar
        replay's `block_problem` checks)."""
        n = self.length
        padded = np.zeros((data.shape[0], 8), dtype=np.uint8)
        padded[:, :n] = data[:, :n]
        little = padded.view("<u8")[:, 0]
        big = None
        if self.big_endian:  # the payload reversed, read little-endian: the big-endian int
            flipped = np.zeros_like(padded)
            flipped[:, :n] = data[:, n - 1 :: -1] if n else data[:, :0]
            big = flipped.view("<u8")[:, 0]
        values = {}
        for name, is_big, shift, mask, sign, scale, offset in self.fields:
            word = big if is_big else little
            assert word is not None  # the big-endian words exist where a field is big-endian
            raw = ((word >> np.uint64(shift)) & np.uint64(mask)).astype(np.int64)
            if sign:
                raw = np.where(raw & sign, raw - (sign << 1), raw)
            values[name] = raw.astype(np.float64) * scale + offset
        return values
