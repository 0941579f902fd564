"""The byte-stream interface between the station (or the boards) and a link.

In the spirit of python-can's ``BusABC``: one small abstract class, so that the station
does not care whether it talks to a USB–serial adapter, a pty, a TCP serial server or a
fault injector wrapped around any of them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from protocol.wire_format import SERIAL


class TransportError(Exception):
    """A link that cannot be opened or used; the message is one sentence for the user."""


class TransportTimeout(TransportError):
    """A write that could not complete in time: nothing is draining the other end."""


class Transport(ABC):
    """A bidirectional link: a byte stream, or for a frame-based link (CAN) a stream of frames.

    ``read`` returns as soon as at least one unit is available (at most ``max_bytes``)
    or an empty sequence once ``timeout_s`` has passed; ``write`` sends all of ``data`` or
    raises `TransportError`. Implementations never buffer without bound. ``wire_format``
    (`protocol.wire_format`) says what the units are and how messages map onto them.
    """

    name: str = "transport"
    wire_format = SERIAL

    @abstractmethod
    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        """Up to ``max_bytes`` received bytes, waiting at most ``timeout_s`` for the first."""

    @abstractmethod
    def write(self, data: bytes) -> None:
        """Send ``data``."""

    @abstractmethod
    def close(self) -> None:
        """Release the link; idempotent."""

    def reset_input(self) -> None:  # noqa: B027 - optional: most links have nothing to flush
        """Discard bytes received but not yet read (stale data from a previous session)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"


class TransportWrapper(Transport):
    """Forwards everything to ``inner``: subclass it to drop, corrupt or delay bytes."""

    def __init__(self, inner: Transport):
        self.inner = inner
        self.name = inner.name
        self.wire_format = inner.wire_format

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        return self.inner.read(max_bytes, timeout_s)

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def close(self) -> None:
        self.inner.close()

    def reset_input(self) -> None:
        self.inner.reset_input()
