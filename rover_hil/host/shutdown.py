"""Stopping a host run on a signal: SIGINT, SIGTERM and SIGHUP all do what Ctrl-C does.

While a `StopSignals` is entered (in the main thread), the first of these signals either
asks a running station to stop (``on_stop``: the station finishes the cycle it is in,
sends zero duties, waits for their reply and writes its log to the end, exactly as at the
end of its duration), or, before the station runs (waiting for a ready file, the
handshake), raises `Interrupted`. The exit status of an interrupted command is
``128 + signal number`` (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP), as a shell
reports a process killed by that signal.
"""

from __future__ import annotations

import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived where nothing could finish cleanly first."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal_name(signum))
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP stop the run while entered; the previous handlers come
    back on exit. ``signum`` is the first stop signal received (or None)."""

    def __init__(self):
        self.signum: int | None = None
        self.on_stop = None  # called with the signal's name while a station runs
        self._previous: dict = {}

    @property
    def name(self) -> str | None:
        return None if self.signum is None else signal_name(self.signum)

    def _handler(self, signum, _frame) -> None:
        if self.signum is None:
            self.signum = signum
        if self.on_stop is not None:
            self.on_stop(signal_name(signum))
            return
        raise Interrupted(signum)

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handler) for s in STOP_SIGNALS}
        return self

    def __exit__(self, *exc_info) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous = {}


__all__ = ["STOP_SIGNALS", "Interrupted", "StopSignals", "signal_name"]
