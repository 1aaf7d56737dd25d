"""Where a DBC signal's bits sit in a payload read as one Python int.

Shared by the encoder's packer and the decoder's unpacker, which both replace cantools'
per-signal Python work with shifts and masks on int.from_bytes of the whole payload.
"""

from __future__ import annotations

from cantools.database.can import Signal


def lsb_shift(signal: Signal, length: int) -> int:
    """Where the signal's least significant bit sits in the payload int.

    Little-endian (Intel) signals: in int.from_bytes(payload, "little"), at the DBC start
    bit. Big-endian (Motorola): in int.from_bytes(payload, "big"), just below the MSB,
    whose network bit number (bit 0 = MSB of byte 0) is byte * 8 + 7 - bit of the DBC's
    start bit (as cantools' utils.start_bit). `length`: the payload's bytes.
    """
    if signal.byte_order == "little_endian":
        return signal.start
    msb = 8 * (signal.start // 8) + 7 - signal.start % 8
    return 8 * length - msb - signal.length
