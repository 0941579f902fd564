"""`memory_ports`: two byte `Port` ends joined in memory, a serial cable inside one process.

For the boards and a host in one process (tests, software in the loop): what one end
writes the other reads, through a bounded buffer; bytes beyond it are dropped and
counted, as those a host never reads are lost on a UART. Ends are safe to use from two
threads; a read waits on a condition variable, not in a loop.
"""

from __future__ import annotations

import threading

from .base import LinkError, Port

DEFAULT_CAPACITY_BYTES = 1 << 16


class _Pipe:
    def __init__(self, capacity: int):
        self.capacity = capacity
        self.data = bytearray()
        self.dropped = 0
        self.closed = False
        self.ready = threading.Condition()


class MemoryPort(Port):
    """One end: reads from ``inbound``, writes to ``outbound``."""

    def __init__(self, inbound: _Pipe, outbound: _Pipe, name: str):
        self._in, self._out = inbound, outbound
        self.name = name

    @property
    def dropped_bytes(self) -> int:
        """Bytes this end wrote that the other end's buffer had no room for."""
        return self._out.dropped

    def read(self, max_units: int, timeout_s: float) -> bytes:
        pipe = self._in
        with pipe.ready:
            if not pipe.data and not pipe.closed and timeout_s > 0:
                pipe.ready.wait(timeout_s)
            data = bytes(pipe.data[:max_units])
            del pipe.data[:max_units]
            return data

    def write(self, units: bytes) -> None:
        pipe = self._out
        with pipe.ready:
            if pipe.closed:
                raise LinkError(f"{self.name}: the other end is closed")
            room = pipe.capacity - len(pipe.data)
            pipe.data += units[:room]
            pipe.dropped += max(0, len(units) - room)
            pipe.ready.notify_all()

    def reset_input(self) -> None:
        with self._in.ready:
            self._in.data.clear()

    def close(self) -> None:
        for pipe in (self._in, self._out):
            with pipe.ready:
                pipe.closed = True
                pipe.ready.notify_all()


def memory_ports(capacity_bytes: int = DEFAULT_CAPACITY_BYTES,
                 names: tuple[str, str] = ("memory:host", "memory:boards")
                 ) -> tuple[MemoryPort, MemoryPort]:
    """Two joined ends (host, boards)."""
    to_boards, to_host = _Pipe(capacity_bytes), _Pipe(capacity_bytes)
    return MemoryPort(to_host, to_boards, names[0]), MemoryPort(to_boards, to_host, names[1])


__all__ = ["MemoryPort", "memory_ports"]
