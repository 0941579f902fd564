"""A recorded CAN log, decoded into the station's CSV log format.

Whatever captured the bus — ``drive --can-log``, python-can's ``can.logger``, ``candump -l``
on the real rover, a Vector ``.asc`` or ``.blf`` — python-can's ``LogReader`` reads it, and
the frames of one board node are assembled into messages as the station does live: the
host's commands as ``tx`` rows, the boards' replies as ``rx`` rows, bad or missing segments
as error rows, with the log's own timestamps as ``wall_time_s`` (seconds since its first
frame). Only the controller's ``diag_*`` columns stay empty: they never cross the bus.
"""

from __future__ import annotations

from pathlib import Path

from protocol.can import BOARD, DEFAULT_BOARD_NODE, HOST, CanDecoder

from .recorder import Recorder


class CanLogError(ValueError):
    """A log file python-can cannot read; one sentence for the user."""


def replay_can_log(path, stream=None, board_node: int = DEFAULT_BOARD_NODE) -> dict:
    """Decode the CAN log at ``path``, writing CSV rows to ``stream``; return the counts
    (the station summary's link part: frames, errors, sequence gaps, by type)."""
    import can

    from rover_hil.link.can import decoder_counters

    commands = CanDecoder(BOARD, board_node)  # assembles what the host sent
    replies = CanDecoder(HOST, board_node)  # and what the boards sent, as the host did
    recorder: Recorder | None = None
    first_timestamp = 0.0
    frames = 0
    try:
        reader = can.LogReader(str(path))
    except (OSError, ValueError, TypeError) as exc:
        raise CanLogError(f"cannot read CAN log {path}: {exc}") from None
    try:
        for message in reader:
            if recorder is None:
                first_timestamp = message.timestamp
                # Rows carry the log's times; the recorder's own clock is not used.
                recorder = Recorder(stream, clock=lambda: 0.0, start_time=0.0)
            frames += 1
            when = message.timestamp - first_timestamp
            if commands.segment_for(message) is not None:
                command = commands.feed(message)
                if command is not None:
                    recorder.sent(command, wall_time_s=when)
                continue
            item = replies.receive(message)
            if item is not None:
                recorder.received([(when, item)])
    except (ValueError, IndexError, UnicodeDecodeError) as exc:
        raise CanLogError(f"{path}: not a CAN log python-can can read ({exc})") from None
    if recorder is None:
        raise CanLogError(f"{path}: no CAN frames in it")
    recorder.close()
    summary = {**decoder_counters(replies), **recorder.summary()}
    summary.update(log=str(Path(path)), can_frames=frames, board_node=board_node,
                   host_incomplete_messages=commands.incomplete_messages,
                   host_stray_segments=commands.stray_segments)
    return summary


__all__ = ["CanLogError", "replay_can_log"]
