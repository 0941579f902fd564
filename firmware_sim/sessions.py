"""A new host session on lockstep boards starts the scenario again.

In lockstep the emulator is a simulation that a host drives one period at a time; a
second ``rover-hil drive`` against it means a new run of the scenario, not the rest of
the last one (board time 12.03 s, the rover where the first run left it). A host says it
is new by its first IDENTIFY_REQUEST, which carries sequence number 0 (a host's link
numbers its messages from 0): one that arrives after the plant has moved starts a new
session; an IDENTIFY from a host further into its session (resynchronising after a
board reset, say) does not. The emulator then stops the plant (its truth log is complete), starts a fresh
one and new boards (board time 0, the same seed: the same sensor noise), and the new
boards answer the IDENTIFY and the CONFIGURE at once; the plant's start-up (a second or
more) is waited for when the first message that needs it comes (`needs_plant`), and that
command is taken once it is ready, so that the watchdog does not count the wait (the
host waits as long for the first reply of a run as for the handshake). The first
session's truth log is the one asked for; session ``n`` writes ``NAME.n.csv`` beside it,
so no run's truth is overwritten, and the ready file names the current one. A repeated
IDENTIFY before any SET_DUTY (a host retrying) is the same session.

In realtime the boards stand for real hardware: the world does not start again because a
host reconnects, and a new session goes on from where the rover is.
"""

from __future__ import annotations

from pathlib import Path

from protocol import Frame


def starts_new_session(board, item) -> bool:
    """Whether ``item``, just received by ``board``, begins a new host session: the first
    message of a host that has just opened its link (sequence number 0) is an
    IDENTIFY_REQUEST, and the plant has moved since the last session began."""
    return (board.lockstep and type(item) is Frame and item.msg_type == "IDENTIFY_REQUEST"
            and item.seq == 0 and board.plant.steps > 0)


def needs_plant(item) -> bool:
    """Whether the boards need their plant to handle ``item`` (a command, a heartbeat)."""
    return type(item) is Frame and item.msg_type in ("SET_DUTY", "HEARTBEAT")


def session_truth_log(path: str | None, session: int) -> str | None:
    """Where session ``session`` (1, 2, …) writes its ground truth."""
    if path is None or session == 1:
        return path
    target = Path(path)
    return str(target.with_name(f"{target.stem}.{session}{target.suffix or '.csv'}"))


__all__ = ["needs_plant", "session_truth_log", "starts_new_session"]
