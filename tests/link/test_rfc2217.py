"""``drive --port rfc2217://...`` against the boards behind a real RFC 2217 server (pyserial's
own `serial.rfc2217.PortManager`, as in pyserial's examples/rfc2217_server.py), serving the
emulator's pty in this test's process."""

from __future__ import annotations

import contextlib
import json
import socket
import threading

import serial
import serial.rfc2217

from tests.harness import run_drive


class _PtySerial(serial.Serial):
    """A pty has no modem lines: report them idle instead of failing the ioctls."""

    cts = dsr = cd = True
    ri = False

    def _update_dtr_state(self):
        pass

    def _update_rts_state(self):
        pass

    def _update_break_state(self):
        pass


class Rfc2217Server:
    """One client at a time on 127.0.0.1:``port``, bridged to the serial ``device``."""

    def __init__(self, device: str):
        self.device = device
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port = self._listener.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        with contextlib.suppress(OSError):
            while not self._stop.is_set():
                client, _ = self._listener.accept()
                with client, _PtySerial(self.device, timeout=0.05) as line:
                    self._bridge(client, line)

    def _bridge(self, client: socket.socket, line: serial.Serial) -> None:
        lock = threading.Lock()

        class Connection:
            def write(self, data: bytes) -> None:
                with lock:
                    client.sendall(data)

        connection = Connection()
        manager = serial.rfc2217.PortManager(line, connection)
        done = threading.Event()

        def to_client() -> None:
            with contextlib.suppress(OSError, serial.SerialException):
                while not done.is_set():
                    data = line.read(line.in_waiting or 1)
                    if data:
                        connection.write(b"".join(manager.escape(data)))

        reader = threading.Thread(target=to_client, daemon=True)
        reader.start()
        try:
            while data := client.recv(4096):
                line.write(b"".join(manager.filter(data)))
        except OSError:
            pass
        finally:
            done.set()
            reader.join(5)

    def close(self) -> None:
        self._stop.set()
        self._listener.close()
        self._thread.join(5)


def test_drive_runs_over_rfc2217(emulator):
    board = emulator()
    server = Rfc2217Server(board.port)
    try:
        result = run_drive("--port", f"rfc2217://127.0.0.1:{server.port}", "--duration", "0.3",
                           "--json")
    finally:
        server.close()
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    summary = json.loads(result.stdout)
    assert summary["control_cycles"] == 30
    assert summary["crc_errors"] == 0 and summary["seq_gaps"] == 0
