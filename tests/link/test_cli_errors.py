"""User errors on the command line that used to end in a traceback (or 180,000 log
lines): each is now one sentence naming the problem and a non-zero exit."""

from __future__ import annotations

import socket
import subprocess

import pytest

from tests.harness import run_cli, run_drive


def _one_sentence_error(result: subprocess.CompletedProcess, *needles: str) -> str:
    assert result.returncode != 0
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout
    message = result.stderr.strip()
    assert len(message.splitlines()) == 1, message
    for needle in needles:
        assert needle in message, message
    return message


def _free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_emulate_with_a_ready_file_in_a_missing_folder(tmp_path):
    missing = tmp_path / "no-such-folder"
    _one_sentence_error(run_cli("emulate", "--ready-file", str(missing / "ready.json")),
                        "ready file", f"folder {missing} does not exist")


@pytest.mark.parametrize("option", ["--stats-file", "--truth-log"])
def test_emulate_with_another_output_in_a_missing_folder(tmp_path, option):
    _one_sentence_error(run_cli("emulate", option, str(tmp_path / "nope" / "x")), "does not exist")


def test_a_can_interface_whose_vendor_library_is_missing():
    # python-can's kvaser driver raises NameError when Kvaser's canlib is not installed.
    pytest.importorskip("can.interfaces.kvaser")
    message = _one_sentence_error(
        run_drive("--link", "can", "--can-interface", "kvaser", "--can-channel", "0"), "kvaser")
    assert "vendor" in message or "not available" in message


@pytest.mark.parametrize("url", ["socket://127.0.0.1", "socket://127.0.0.1:", "socket://:4000",
                                 "rfc2217://localhost", "socket://127.0.0.1:http"])
def test_a_tcp_url_without_a_port_number(url):
    _one_sentence_error(run_drive("--port", url), url, "HOST:PORT")


def test_a_refused_socketcand_is_one_line_and_an_exit():
    port = _free_tcp_port()  # nothing listens there
    result = run_drive("--link", "can", "--can-interface", "socketcand", "--can-channel", "can0",
                       "--can-option", "host=127.0.0.1", "--can-option", f"port={port}")
    _one_sentence_error(result, f"127.0.0.1:{port}", "connection refused")
    assert result.stdout == ""
