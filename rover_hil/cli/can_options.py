"""The CAN options that ``emulate`` and ``drive`` share, as a `rover_hil.link.can.CanConfig`."""

from __future__ import annotations

import click

from protocol.can import DEFAULT_BITRATE, DEFAULT_BOARD_NODE
from rover_hil.link.can_config import CanConfig


def parse_bus_options(pairs: tuple[str, ...]) -> dict:
    """``KEY=VALUE`` pairs for the python-can interface; values as python-can's own config
    reads them (numbers, booleans, else text)."""
    if not pairs:
        return {}
    import can  # only now: a serial run never loads python-can

    options = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise click.BadParameter(f"{pair!r}: use KEY=VALUE, e.g. sleep_after_open=0",
                                     param_hint="--can-option")
        options[key.strip()] = can.util.cast_from_string(value.strip())
    return options


def can_bus_options(function):
    """--can-interface, --can-channel, --can-bitrate, --can-node, --can-option, --can-config,
    --can-log."""
    decorators = [
        click.option("--can-interface", default=None, metavar="NAME",
                     help="python-can interface: socketcan, slcan, socketcand, pcan, kvaser, ... "
                          "[default: drive: CAN_INTERFACE or python-can's config file; "
                          "emulate: an emulated SLCAN adapter on a new pty]"),
        click.option("--can-channel", default=None, metavar="CHANNEL",
                     help="Its channel: vcan0, can0, an adapter's /dev/ttyACM0, ... "
                          "[default: drive: CAN_CHANNEL or python-can's config file]"),
        click.option("--can-bitrate", type=click.IntRange(min=10_000, max=1_000_000), default=None,
                     help=f"Bus bitrate, bit/s.  [default: CAN_BITRATE, else {DEFAULT_BITRATE}]"),
        click.option("--can-node", type=click.IntRange(1, 15), default=None,
                     help="The boards' node number (in every identifier, protocol/SPEC.md).  "
                          f"[default: {DEFAULT_BOARD_NODE}; drive --ready-file: the "
                          "emulator's, which a given one must match]"),
        click.option("--can-option", "can_option_pairs", multiple=True, metavar="KEY=VALUE",
                     help="A further python-can interface argument (repeatable), e.g. "
                          "sleep_after_open=0 for slcan, host=... for socketcand."),
        click.option("--can-config", type=click.Path(dir_okay=False, exists=True), default=None,
                     help="A python-can configuration file (INI, [default] section)."),
        click.option("--can-log", type=click.Path(dir_okay=False), default=None,
                     help="Log every CAN frame with python-can's writer for the suffix: .log "
                          "(candump), .asc, .blf, .csv, .trc."),
    ]
    for decorator in reversed(decorators):
        function = decorator(function)
    return function


def can_config_from(kwargs: dict) -> CanConfig:
    """Pops the options `can_bus_options` added."""
    node = kwargs.pop("can_node")
    return CanConfig(
        interface=kwargs.pop("can_interface"),
        channel=kwargs.pop("can_channel"),
        bitrate=kwargs.pop("can_bitrate"),
        node=DEFAULT_BOARD_NODE if node is None else node,
        node_given=node is not None,
        options=parse_bus_options(kwargs.pop("can_option_pairs")),
        config_file=kwargs.pop("can_config"),
        log=kwargs.pop("can_log"),
    )
