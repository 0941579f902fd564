"""The CAN variant of the host link across real process boundaries, on this machine (no
kernel CAN): the boards behind an emulated SLCAN USB–CAN adapter on a pty, the host on
python-can's stock ``slcan`` driver, as with a real adapter. (The kernel's socketcan/vcan
path is tests/vcan.)"""

from __future__ import annotations

import json
import os
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from protocol import MESSAGES, CanDecoder, can_budget
from protocol.can import HOST, message_segments
from rover_hil.discrepancy.runs.log import read_run_log
from tests.harness import read_log, run_cli, run_drive

from .test_traction import run_demo

DBC = Path(__file__).resolve().parents[2] / "protocol" / "rover.dbc"
TELEMETRY_FIELDS = MESSAGES["TELEMETRY"].field_names


def can_emulator(emulator, *extra, **kwargs):
    return emulator("--link", "can", *extra, pty=False, **kwargs)


@pytest.mark.parametrize("log_suffix", [".blf", ".asc"])
def test_closed_loop_over_the_emulated_slcan_adapter_accounts_for_every_frame(emulator, tmp_path,
                                                                             log_suffix):
    board = can_emulator(emulator)
    assert board.info["link"] == "can" and board.info["can_interface"] == "slcan"
    log, can_log = tmp_path / "link.csv", tmp_path / f"host{log_suffix}"
    result = run_drive("--ready-file", str(board.ready_file), "--duration", "1",
                       "--controller", "constant", "--set", "duty=0.4",
                       "--log", str(log), "--can-log", str(can_log), "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["link"] == "can"
    assert summary["control_cycles"] == 100
    # Every message, and every CAN frame of it, accounted for: no loss, nothing stray.
    assert summary["incomplete_messages"] == summary["stray_segments"] == 0
    assert summary["length_errors"] == summary["seq_gaps"] == summary["nacks"] == 0
    # Lockstep: one TELEMETRY per SET_DUTY, the handshake's two replies besides.
    assert summary["rx_by_type"]["TELEMETRY"] == summary["tx_by_type"]["SET_DUTY"]
    assert summary["frames_rx"] == summary["rx_by_type"]["TELEMETRY"] + 2
    rows = read_log(log)
    assert sum(r["direction"] == "rx" for r in rows) == summary["frames_rx"]
    assert sum(r["direction"] == "tx" for r in rows) == summary["frames_tx"]
    telemetry_frames = len(message_segments("TELEMETRY", "board"))
    set_duty_frames = len(message_segments("SET_DUTY", HOST))
    bus = summary["bus"]
    assert bus["can_frames"] == summary["can_frames_rx"] + summary["can_frames_tx"]
    # 100 control cycles in 1 s of board time, each a SET_DUTY and a TELEMETRY.
    per_cycle = telemetry_frames + set_duty_frames
    assert bus["frames_per_s"] == pytest.approx(100 * per_cycle, rel=0.05)
    assert bus["can_frames"] == (per_cycle * summary["rx_by_type"]["TELEMETRY"]
                                 + 2 * 2)  # IDENTIFY and CONFIGURE with their one-frame answers
    assert 0 < bus["load_percent"] < bus["load_percent_worst_stuffing"] < 100
    # The host's python-can log holds the same frames, readable by python-can.
    logged = list(can.LogReader(str(can_log)))
    assert len(logged) == bus["can_frames"]
    board.stop()  # the plant flushes its truth log when the boards stop it
    truth = read_log(board.truth_log)
    assert float(truth[-1]["x_m"]) > 0.05  # the rover moved


def test_recorded_can_traffic_decodes_with_cantools_as_with_the_codec(emulator, tmp_path):
    board = can_emulator(emulator, seed=3)
    log, can_log = tmp_path / "link.csv", tmp_path / "host.log"
    result = run_drive("--ready-file", str(board.ready_file), "--duration", "0.3",
                       "--log", str(log), "--can-log", str(can_log))
    assert result.returncode == 0, result.stderr
    frames = list(can.LogReader(str(can_log)))  # candump format, as python-can writes it
    assert frames and all(f.channel for f in frames)
    # Replayed through the codec: the same TELEMETRY values the station logged.
    decoder = CanDecoder(HOST)
    replayed = [m for m in decoder.feed_all(f for f in frames if f.is_rx)
                if m.msg_type == "TELEMETRY"]
    logged = [r for r in read_log(log) if r["direction"] == "rx" and r["msg_type"] == "TELEMETRY"]
    assert len(replayed) == len(logged) > 20
    for message, row in zip(replayed, logged, strict=True):
        assert {n: repr(message.fields[n]) for n in TELEMETRY_FIELDS} == {
            n: repr(type(message.fields[n])(row[n])) for n in TELEMETRY_FIELDS}
    # And through the DBC file: cantools gives each signal the codec's value.
    db = cantools.database.load_file(str(DBC))
    telemetry_ids = {s.can_id() for s in message_segments("TELEMETRY", "board")}
    checked = 0
    for message, frame_group in zip(replayed, _telemetry_groups(frames, telemetry_ids), strict=True):
        for frame in frame_group:
            signals = db.decode_message(frame.arbitration_id, bytes(frame.data), decode_choices=False)
            for name, value in signals.items():
                if name in ("seq", "seq_tag"):
                    continue
                assert value == pytest.approx(message.fields[name], rel=1e-12, abs=1e-12), name
                checked += 1
    assert checked == len(replayed) * len(TELEMETRY_FIELDS)
    # `rover-hil can-decode` turns the CAN log back into the station's CSV log.
    decoded = tmp_path / "decoded.csv"
    result = run_cli("can-decode", str(can_log), "--out", str(decoded), "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["incomplete_messages"] == 0

    def comparable(rows):  # the log's clock differs; the controller's diagnostics stay home
        return [{k: v for k, v in r.items() if k != "wall_time_s" and not k.startswith("diag")}
                for r in rows]

    assert comparable(read_log(decoded)) == comparable(read_log(log))
    # ... which the discrepancy workflow on run logs reads as it reads the station's log
    from_can, from_station = read_run_log(decoded), read_run_log(log)
    assert from_can.time_s.tolist() == from_station.time_s.tolist()
    assert from_can.duty.tolist() == from_station.duty.tolist()
    for channel, values in from_station.measured.items():
        np.testing.assert_array_equal(from_can.measured[channel], values)


def test_can_decode_of_a_file_that_is_no_can_log_is_one_sentence(tmp_path):
    bogus = tmp_path / "bogus.log"
    bogus.write_text("this is not candump output\n")
    result = run_cli("can-decode", str(bogus), "--out", str(tmp_path / "out.csv"))
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert "bogus.log" in result.stderr
    assert not (tmp_path / "out.csv").exists()


def _telemetry_groups(frames, telemetry_ids):
    group = []
    count = len(telemetry_ids)
    for frame in frames:
        if frame.is_rx and frame.arbitration_id in telemetry_ids:
            group.append(frame)
            if len(group) == count:
                yield group
                group = []


def test_fig12_gives_the_same_trajectory_over_can_as_over_serial(tmp_path):
    serial_out, serial = run_demo(tmp_path / "serial", "--seed", "5")
    can_out, over_can = run_demo(tmp_path / "can", "--seed", "5", "--link", "can")
    for name in ("speed", "slip"):
        assert over_can[name]["link"]["link"] == "can"
        assert "bus" in over_can[name]["link"] and "bus" not in serial[name]["link"]
        # Same raw integers on both wires, so the same duties, so the same physics: the
        # ground truth is identical, not merely close.
        assert (can_out / name / "truth.csv").read_text() == (serial_out / name / "truth.csv").read_text()
        ignored = ("wall_time_s", "bytes")
        serial_rows = [{k: v for k, v in r.items() if k not in ignored}
                       for r in read_log(serial_out / name / "link.csv")]
        can_rows = [{k: v for k, v in r.items() if k not in ignored}
                    for r in read_log(can_out / name / "link.csv")]
        assert can_rows == serial_rows
        assert len(list(can.LogReader(str(can_out / name / "can.log")))) == \
            over_can[name]["link"]["bus"]["can_frames"]
    for key in ("max_slip", "distance_m", "final_sinkage_m"):
        assert over_can["slip"][key] == serial["slip"][key]


@pytest.mark.parametrize("how", ["environment", "config file"])
def test_the_bus_can_come_from_python_cans_own_configuration(emulator, tmp_path, how):
    board = can_emulator(emulator)
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    args = ["--link", "can", "--duration", "0.2", "--json"]
    if how == "environment":
        env.update(CAN_INTERFACE="slcan", CAN_CHANNEL=board.info["can_channel"])
        args += ["--can-option", "sleep_after_open=0"]
    else:
        config = tmp_path / "can.ini"
        config.write_text(f"[default]\ninterface = slcan\nchannel = {board.info['can_channel']}\n"
                          "bitrate = 500000\nsleep_after_open = 0\n")
        args += ["--can-config", str(config)]
    result = run_drive(*args, env=env)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["link"] == "can" and summary["control_cycles"] == 20
    assert summary["port"] == f"slcan:{board.info['can_channel']}"


def test_a_paced_realtime_bus_carries_no_more_than_its_bitrate(emulator):
    board = emulator("--link", "can", "--can-bitrate", "125000", lockstep=False, pace=True,
                     pty=False)
    assert board.info["paced"]
    result = run_drive("--ready-file", str(board.ready_file), "--duration", "1.5", "--rate", "0",
                       "--watchdog", "2", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    budget = can_budget(125_000)
    # Each SET_DUTY + TELEMETRY exchange needs its bits on the bus: at 125 kbit/s that caps
    # request/response control well below the 100+ Hz a virtual bus would allow.
    assert summary["control_rate_hz"] <= 1 / budget.exchange_time_s * 1.02
    assert summary["bus"]["wall_load_percent"] <= 102


def test_a_host_at_another_bitrate_hears_nothing_and_says_so(emulator):
    board = can_emulator(emulator)
    result = run_drive("--ready-file", str(board.ready_file), "--can-bitrate", "250000",
                       "--connect-timeout", "0.5", "--duration", "1")
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert "no board node 1 answered" in result.stderr and "bitrate" in result.stderr
    # The boards carried on: a host at the right bitrate is served.
    result = run_drive("--ready-file", str(board.ready_file), "--duration", "0.2", "--json")
    assert result.returncode == 0, result.stderr
    assert board.stop() == 0
    assert board.stats()["bitrate_mismatch_frames"] > 0


@pytest.mark.parametrize(("args", "message"), [
    (("--link", "can"), "no CAN interface given"),
    (("--link", "can", "--can-interface", "slcan", "--can-channel", "/dev/nonexistent-adapter",
      "--can-option", "sleep_after_open=0"), "cannot open CAN slcan channel /dev/nonexistent-adapter"),
    (("--link", "can", "--can-interface", "no-such-interface", "--can-channel", "x"), "no-such-interface"),
    # Either no SocketCAN in this kernel, or no such interface: one sentence both ways.
    (("--link", "can", "--can-interface", "socketcan", "--can-channel", "nosuchcan0"),
     "cannot open CAN socketcan channel nosuchcan0"),
    (("--link", "can", "--port", "/dev/ttyUSB0"), "--port is a serial port"),
    (("--port", "/dev/ttyUSB0", "--can-channel", "vcan0"), "need --link can"),
])
def test_bad_can_options_get_one_sentence(args, message):
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    result = run_drive(*args, "--duration", "1", env=env)
    assert result.returncode != 0
    assert message in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
