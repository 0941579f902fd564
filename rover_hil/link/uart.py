"""What a UART makes of bytes sent at another baud rate (8N1).

A pty has no baud rate, so a host configured for the wrong one would talk to the
emulated boards perfectly well — unlike a real serial line. The boards' link looks at
the rate the host set on the pty (`BaudMismatch`) and, when it differs from theirs,
passes the bytes through this model of the mismatch in both directions (`resample`):
the sender's bit stream (start bit 0, eight data bits LSB first, stop bit 1, idle 1) is
sampled by a receiver that waits for a falling edge and then samples bit centres at its
own rate. A byte whose stop bit reads
0 is a framing error, delivered as 0x00 (the Linux tty default without PARMRK).
"""

from __future__ import annotations

import math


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


# How often the host's line rate is looked at: on every read that brought bytes, before
# sending when the last look is older than LINE_CHECK_AT_SEND_S (a host that just opened
# the port at another rate gets no valid frame before its first bytes arrive), and at
# least every LINE_CHECK_PERIOD_S.
LINE_CHECK_PERIOD_S = 0.2
LINE_CHECK_AT_SEND_S = 0.005


class BaudMismatch:
    """The boards' end of a pty at ``baud``: a host at another rate reads and sends garbage.

    ``line`` is anything with ``line_baudrate()`` (a `rover_hil.link.pty.PtyPort`)."""

    def __init__(self, line, baud: int):
        self.line = line
        self.baud = baud
        self.host_baud: int | None = None
        self.mismatched_bytes = 0
        self._checked_at = -math.inf

    @property
    def mismatched(self) -> bool:
        return self.host_baud is not None and self.host_baud != self.baud

    def _look(self, now: float, max_age_s: float) -> None:
        if now - self._checked_at >= max_age_s:
            self.host_baud = self.line.line_baudrate()
            self._checked_at = now

    def outgoing(self, data: bytes, now: float) -> bytes:
        """What the host reads of the boards' ``data`` (a frame, as it is queued)."""
        self._look(now, LINE_CHECK_AT_SEND_S)
        if not self.mismatched:
            return data
        self.mismatched_bytes += len(data)
        return resample(data, self.baud, self.host_baud)

    def incoming(self, data: bytes, now: float) -> bytes:
        """What the boards read of the host's ``data`` (after every read, empty or not)."""
        self._look(now, 0.0 if data else LINE_CHECK_PERIOD_S)
        if not data or not self.mismatched:
            return data
        self.mismatched_bytes += len(data)
        return resample(data, self.host_baud, self.baud)
