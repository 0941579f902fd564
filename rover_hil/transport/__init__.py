"""Links between the host station and the boards: one `Transport` interface, several kinds.

- `SerialTransport`: any pyserial device or URL (``/dev/ttyUSB0``, ``/dev/pts/N``,
  ``socket://``, ``rfc2217://``, ``spy://``, ``loop://``).
- `PtyTransport`: the master end of a new pseudo-terminal (what ``rover-hil emulate``
  listens on); its ``slave_path`` is the port a host opens.
- `can_bus.CanTransport`: any python-can bus (socketcan, slcan, socketcand, pcan, kvaser,
  ...); it carries CAN frames rather than bytes (imported on demand: python-can is only
  loaded by programs that use CAN).
- `TransportWrapper`: forwards everything; `CorruptingTransport` is one that injects
  seeded line noise (bit flips, truncated and dropped frames, garbage, oversize runs);
  `can_faults.CanFaultTransport` the CAN bus's faults (lost, repeated, swapped, short frames).
"""

from .base import Transport, TransportError, TransportTimeout, TransportWrapper
from .faults import CorruptingTransport, Corruption, CorruptionCounts
from .pty import PtyTransport
from .serial_port import SerialTransport, is_url


def open_transport(port: str, baudrate: int = 115_200, **kwargs) -> SerialTransport:
    """Open ``port`` (a device path or a pyserial URL); raises `TransportError`."""
    return SerialTransport(port, baudrate, **kwargs)


__all__ = [
    "Corruption",
    "CorruptingTransport",
    "CorruptionCounts",
    "PtyTransport",
    "SerialTransport",
    "Transport",
    "TransportError",
    "TransportTimeout",
    "TransportWrapper",
    "is_url",
    "open_transport",
]
