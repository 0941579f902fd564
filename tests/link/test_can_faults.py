"""CAN bus faults on a real closed loop (boards behind the emulated SLCAN adapter, in their
own process): lost, repeated, swapped and short frames are counted, never mis-assembled,
and the link recovers."""

from __future__ import annotations

import pytest

from rover_hil.host.control import SpeedController
from rover_hil.host.recorder import Recorder
from rover_hil.host.station import Station, StationConfig
from rover_hil.link.can import BusPort, CanLink, open_can_bus
from rover_hil.link.can_config import CanConfig
from rover_hil.link.faults import CanFaults, FaultyBus
from tests.harness import clean_identify_exchange

FAULTS = CanFaults(drop=0.005, truncate=0.005, duplicate=0.02, swap=0.005)


@pytest.mark.parametrize("seed", [1, 2])
def test_lost_repeated_swapped_and_short_frames_are_counted_and_the_link_recovers(emulator, seed):
    board = emulator("--link", "can", lockstep=True, pty=False)
    config = CanConfig("slcan", board.info["can_channel"], options={"sleep_after_open": 0})
    faulty = FaultyBus(BusPort(open_can_bus(config.resolve())), read=FAULTS, write=FAULTS,
                       seed=seed, skip_frames=4)  # the handshake's frames go through untouched
    link = CanLink(faulty)
    controller = SpeedController()
    recorder = Recorder(None, tuple(controller.diagnostics()))
    station = Station(link, controller, recorder,
                      StationConfig(watchdog_timeout_s=10.0, reply_timeout_s=0.1))
    station.connect()
    run = station.run(2.0)
    # Faults off, then one more exchange: a message lost at the very end shows as a gap too.
    faulty.set_faults(read=CanFaults(), write=CanFaults())
    clean_identify_exchange(link, recorder)
    recorder.close()
    summary = station.summary()
    link.close()
    assert board.stop() == 0
    stats = board.stats()
    reading, writing = faulty.reading.counts, faulty.writing.counts

    # (A resent command whose first copy did arrive advances the lockstep plant as well.)
    assert run["stopped_by"] == "duration" and run["duration_s"] == pytest.approx(2.0, abs=0.03)
    assert run["reply_timeouts"] > 0 and run["faults"] == 0
    assert reading.drops and reading.duplicates and writing.drops and writing.duplicates
    # Host side: every short frame is a length error; a repeat of the segment just taken is
    # ignored, not a loss; every message that did not arrive whole is a sequence gap.
    assert summary["length_errors"] == reading.short_frames_sent_on >= reading.truncations > 0
    assert 0 < summary["duplicate_segments"] <= reading.duplicates
    lost = stats["board"]["frames_tx"] - summary["frames_rx"]
    assert lost > 0 and summary["frames_lost"] == lost
    assert summary["incomplete_messages"] + summary["stray_segments"] > 0
    # Board side, the same on what the host sent.
    assert stats["board"]["length_errors"] == writing.short_frames_sent_on
    assert stats["board"]["duplicate_segments"] <= writing.duplicates
    damaged = writing.drops + writing.truncations + 2 * writing.swaps
    assert summary["frames_tx"] - damaged <= stats["board"]["frames_rx"] < summary["frames_tx"]
