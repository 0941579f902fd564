"""`BusPacer`: one shared bus, frames at their bit time, bounded queues."""

from __future__ import annotations

import can
import pytest

from protocol.budget import frame_bits
from rover_hil.link.pacing import BusPacer

BITRATE = 125_000


def test_a_frame_is_due_when_its_last_bit_is_on_the_bus():
    pacer = BusPacer(BITRATE)
    frames = ((0x101, bytes(8)), (0x111, bytes(6)))
    assert pacer.push_tx(frames, at=10.0)
    first = 10.0 + frame_bits(8) / BITRATE
    second = first + frame_bits(6) / BITRATE
    assert pacer.next_deadline() == pytest.approx(first)
    assert pacer.due_tx(first - 1e-6) == []
    assert pacer.due_tx(first) == [frames[0]]
    assert pacer.due_tx(second) == [frames[1]]


def test_host_frames_and_board_frames_share_the_bus():
    pacer = BusPacer(BITRATE)
    host = can.Message(arbitration_id=0x041, data=bytes(6), is_extended_id=False)
    pacer.push_rx(pacer.occupy_rx(len(host.data), now=0.0), host)
    pacer.push_tx(((0x101, bytes(8)),), at=0.0)
    host_done = frame_bits(6) / BITRATE
    ((arrived, message),) = pacer.due_rx(host_done)  # with the time its last bit was in
    assert message is host and arrived == pytest.approx(host_done)
    # The board's frame waited for the host's to leave the bus.
    assert pacer.due_tx(host_done) == []
    assert pacer.due_tx(host_done + frame_bits(8) / BITRATE) == [(0x101, bytes(8))]


def test_a_full_transmit_queue_drops_whole_messages():
    pacer = BusPacer(BITRATE, capacity_frames=20)
    message = tuple((0x100 + i, bytes(8)) for i in range(13))
    assert pacer.push_tx(message, at=0.0)
    assert not pacer.push_tx(message, at=0.0)
    assert pacer.frames_dropped == 13
    assert len(pacer.due_tx(1e9)) == 13
