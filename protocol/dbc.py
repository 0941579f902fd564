"""Generates `protocol/rover.dbc`: the CAN variant of the protocol (`protocol.can`) as a DBC file.

    python -m protocol.dbc                    # (re)write protocol/rover.dbc (board node 1)
    python -m protocol.dbc --stdout           # print it instead
    python -m protocol.dbc --check            # exit 1 if the committed file is out of date
    python -m protocol.dbc --node 3           # print the file for board node 3
    python -m protocol.dbc --node 3 --out F   # ... or write it to F

The database is built with cantools' object model from `protocol.can.SEGMENTS` and
`protocol.messages` and written by cantools; nothing here formats DBC text. One DBC message
per CAN frame (segment), signals little-endian at their byte offsets with the field's wire
type, scale, unit and range. The file is cp1252, as DBC files are by convention and as
`cantools.database.load_file` reads them (the units use "²").
"""

from __future__ import annotations

import argparse
import enum
from collections import OrderedDict
from pathlib import Path

from cantools.database.can import Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion

from .can import DEFAULT_BOARD_NODE, HOST, MAX_BOARD_NODE, SEGMENTS, SEQ, SEQ_TAG, Segment
from .framing import PROTOCOL_VERSION
from .generated import generated_file_main
from .messages import MEMBER_DOCS, MESSAGES, WIRE_TYPES, Field

DBC_PATH = Path(__file__).with_name("rover.dbc")
DBC_ENCODING = "cp1252"
HOST_NAME = "HOST"
BOARD_NAME = "BOARD"
# The default control period: firmware_sim's BoardConfig.control_period_s (lockstep) and a
# 100 Hz control loop. Only the control-loop messages are periodic; the rest are on demand.
CONTROL_PERIOD_MS = 10
CYCLIC_MESSAGES = ("SET_DUTY", "TELEMETRY")


def _plain(text: str) -> str:
    """Comment text for CAN tools: ASCII arrows and ellipses, no Markdown backticks."""
    return text.replace("→", "->").replace("…", "...").replace("`", "")


def _flag_bits(values: type[enum.IntFlag]) -> str:
    bits = ", ".join(f"0x{member.value:02X} {member.name} ({MEMBER_DOCS[values][member.name]})"
                     for member in values)
    return f"Bit field ({values.__name__}): {bits}; other bits reserved (0)."


def _field_comment(field: Field) -> str:
    comment = f"{field.description[:1].upper()}{field.description[1:]}."
    if field.values is not None and issubclass(field.values, enum.IntFlag):
        comment += " " + _flag_bits(field.values)
    elif field.values is not None:
        comment += f" Values: {field.values.__name__}."
    return _plain(comment)


def _link_comment(segment: Segment, signal: str) -> str:
    if signal == SEQ:
        comment = (f"Sequence number of this {segment.message} message: the sender's u16 "
                   "counter, as in the serial header (+1 per message sent, wraps 65535 -> 0).")
        if segment.count > 1:
            later = "Segment 2 carries" if segment.count == 2 else f"Segments 2..{segment.count} carry"
            comment += (f" {later} its low byte as {SEQ_TAG}; the message is assembled when its "
                        "last segment arrives.")
        return comment
    first = next(s for s in SEGMENTS if s.message == segment.message
                 and s.direction == segment.direction and s.index == 0)
    return (f"seq & 0xFF of this {segment.message} message ({SEQ} of frame {first.name}): a receiver "
            f"discards the message if it does not match, or if this segment is not the next "
            f"one expected.")


def _signal(segment: Segment, offset: int, name: str, receiver: str) -> Signal:
    wire = WIRE_TYPES[segment.signal_wire(name)]
    field = next((f for f in MESSAGES[segment.message].fields if f.name == name), None)
    if field is None:  # seq / seq_tag: the link signals
        conversion = BaseConversion.factory(scale=1, offset=0)
        low, high, unit, comment = wire.minimum, wire.maximum, None, _link_comment(segment, name)
    else:
        choices = None
        if field.values is not None and not issubclass(field.values, enum.IntFlag):
            choices = OrderedDict((int(member), member.name) for member in field.values)
        scale = 1 if field.scale is None else float(field.scale)
        conversion = BaseConversion.factory(scale=scale, offset=0, choices=choices)
        (low, high), unit, comment = field.range, field.unit or None, _field_comment(field)
    return Signal(name, start=offset * 8, length=wire.size * 8, byte_order="little_endian",
                  is_signed=wire.minimum < 0, conversion=conversion, minimum=low, maximum=high,
                  unit=unit, comment=comment, receivers=[receiver])


def _message_comment(segment: Segment) -> str:
    message = MESSAGES[segment.message]
    where = (f"segment {segment.index + 1} of {segment.count}" if segment.count > 1
             else "one frame")
    comment = (f"Protocol message {message.name} (type 0x{message.type_id:02X}, "
               f"{segment.direction}), {where}. {message.description}")
    if segment.message in CYCLIC_MESSAGES:
        comment += (f" Cycle time {CONTROL_PERIOD_MS} ms: the default control period; in "
                    "lockstep (telemetry_rate_hz = 0) SET_DUTY and TELEMETRY are event-driven: "
                    "each SET_DUTY is answered by one TELEMETRY.")
    return _plain(comment)


def build_database(board_node: int = DEFAULT_BOARD_NODE) -> Database:
    """The cantools database of every CAN frame for ``board_node``."""
    if not 1 <= board_node <= MAX_BOARD_NODE:
        raise ValueError(f"CAN board node {board_node!r} outside [1, {MAX_BOARD_NODE}]")
    messages = []
    for segment in SEGMENTS:
        sender, receiver = ((HOST_NAME, BOARD_NAME) if segment.sender == HOST
                            else (BOARD_NAME, HOST_NAME))
        signals = [_signal(segment, offset, name, receiver) for offset, name in segment.offsets()]
        cycle_time = CONTROL_PERIOD_MS if segment.message in CYCLIC_MESSAGES else None
        messages.append(Message(frame_id=segment.can_id(board_node), name=segment.name,
                                length=segment.dlc, signals=signals,
                                comment=_message_comment(segment), senders=[sender],
                                cycle_time=cycle_time, is_extended_frame=False))
    nodes = [
        Node(HOST_NAME, comment="Host station, CAN node 0: control loop, configuration."),
        Node(BOARD_NAME, comment=f"Rover CPU boards, CAN board node {board_node}: PWM motor "
                                 f"drivers and sensors. Identifiers: function << 4 | {board_node}."),
    ]
    version = (f"rover-hil protocol {PROTOCOL_VERSION}, board node {board_node}: generated by "
               "python -m protocol.dbc, do not edit")
    return Database(messages=messages, nodes=nodes, version=version)


def render(board_node: int = DEFAULT_BOARD_NODE) -> str:
    """The text of the DBC file for ``board_node`` (rover.dbc is node 1)."""
    return build_database(board_node).as_dbc_string()


def _node(text: str) -> int:
    try:
        node = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= node <= MAX_BOARD_NODE:
        raise argparse.ArgumentTypeError(f"board node {node} outside [1, {MAX_BOARD_NODE}]")
    return node


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--node", type=_node, default=DEFAULT_BOARD_NODE, metavar="N",
                        help=f"board node 1..{MAX_BOARD_NODE} (default {DEFAULT_BOARD_NODE}, "
                             f"the committed file); another node prints or writes --out FILE")


def main(argv: list[str] | None = None) -> int:
    return generated_file_main(
        "python -m protocol.dbc", __doc__, DBC_PATH, lambda args: render(args.node), argv,
        encoding=DBC_ENCODING, newline="", add_arguments=_add_arguments,
        is_committed=lambda args: args.node == DEFAULT_BOARD_NODE)


if __name__ == "__main__":
    raise SystemExit(main())
