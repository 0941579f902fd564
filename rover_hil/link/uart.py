"""What a UART makes of bytes sent at another baud rate (8N1).

A pty has no baud rate, so a host configured for the wrong one would talk to the
emulated boards perfectly well — unlike a real serial line. The boards check the rate
the host set on the pty and, when it differs from theirs, pass the bytes through this
model of the mismatch in both directions: the sender's bit stream (start bit 0, eight
data bits LSB first, stop bit 1, idle 1) is sampled by a receiver that waits for a
falling edge and then samples bit centres at its own rate. A byte whose stop bit reads
0 is a framing error, delivered as 0x00 (the Linux tty default without PARMRK).
"""

from __future__ import annotations


def _bits(data: bytes) -> list[int]:
    bits = []
    for byte in data:
        bits.append(0)
        bits.extend((byte >> k) & 1 for k in range(8))
        bits.append(1)
    return bits


def resample(data: bytes, sender_baud: float, receiver_baud: float) -> bytes:
    """The bytes a receiver at ``receiver_baud`` reads from ``data`` sent at ``sender_baud``."""
    if sender_baud == receiver_baud or not data:
        return bytes(data)
    bits = _bits(data)
    sender_bit, receiver_bit = 1.0 / sender_baud, 1.0 / receiver_baud
    end = len(bits) * sender_bit

    def line(t: float) -> int:
        index = int(t / sender_bit)
        return bits[index] if index < len(bits) else 1

    out = bytearray()
    cursor = 0.0
    while cursor < end:
        # Next start bit: the first sender bit at or after the cursor that is 0.
        index = int(cursor / sender_bit)
        while index < len(bits) and bits[index] == 1:
            index += 1
        if index >= len(bits):
            break
        edge = max(cursor, index * sender_bit)
        value = 0
        for k in range(8):
            value |= line(edge + (1.5 + k) * receiver_bit) << k
        stop_time = edge + 9.5 * receiver_bit
        out.append(value if line(stop_time) == 1 else 0)
        cursor = stop_time
    return bytes(out)
