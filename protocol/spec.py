"""Generates `protocol/SPEC.md` from the message definitions.

    python -m protocol.spec            # (re)write protocol/SPEC.md
    python -m protocol.spec --stdout   # print it instead
    python -m protocol.spec --check    # exit 1 if the committed file is out of date

The tests run the same comparison, so SPEC.md cannot drift from `protocol.messages`.
"""

from __future__ import annotations

import enum
import re
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

from .budget import can_budget, link_budget
from .can import (
    BOARD,
    CAN_MAX_DLC,
    DEFAULT_BOARD_NODE,
    HOST,
    MAX_BOARD_NODE,
    NODE_BITS,
    SEGMENTS,
    SEQ,
    SEQ_TAG,
    message_segments,
)
from .framing import (
    CRC_INIT,
    DELIMITER,
    HEADER_SIZE,
    MAX_FRAME_LEN,
    MAX_PAYLOAD_LEN,
    MAX_STUFFED_LEN,
    MAX_WIRE_LEN,
    MIN_FRAME_LEN,
    PROTOCOL_VERSION,
    SEQ_MODULUS,
    crc16,
    wire_len,
)
from .generated import generated_file_main
from .messages import (
    BOARD_TO_HOST,
    BOTH_WAYS,
    HOST_TO_BOARD,
    MEMBER_DOCS,
    MESSAGE_LIST,
    VALUE_TYPES,
    WHEELS,
    Field,
    Message,
)

SPEC_PATH = Path(__file__).with_name("SPEC.md")
BUDGET_BAUDS = (57_600, 115_200, 230_400, 460_800, 921_600, 1_000_000)
CAN_BITRATES = (125_000, 250_000, 500_000, 1_000_000)
CAN_FRAMES_TITLE = "CAN frames"
CAN_LOAD_RATE_HZ = 100  # the default control period, 10 ms


def format_number(value: float) -> str:
    return f"{value:.12g}"


def format_scale(scale: Fraction | None) -> str:
    if scale is None:
        return "1 (integer)"
    denominator = scale.denominator
    for factor in (2, 5):
        while denominator % factor == 0:
            denominator //= factor
    if denominator == 1:  # a terminating decimal: print it exactly
        return format(Decimal(scale.numerator) / Decimal(scale.denominator), "f")
    return f"{scale.numerator}/{scale.denominator}"


def _anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^a-z0-9 _-]", "", title.lower()).replace(" ", "-")


def _value_type_title(value_type: type[enum.Enum]) -> str:
    return f"{value_type.__name__}"


def _format_range(field: Field) -> str:
    if field.values is not None:
        title = _value_type_title(field.values)
        return f"see [{title}](#{_anchor(title)})"
    low, high = field.range
    return f"{format_number(low)} … {format_number(high)}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _can_senders(message: Message) -> tuple[str, ...]:
    return {HOST_TO_BOARD: (HOST,), BOARD_TO_HOST: (BOARD,), BOTH_WAYS: (HOST, BOARD)}[
        message.direction]


def _can_frame_count(message: Message) -> str:
    counts = {len(message_segments(message.name, side)) for side in _can_senders(message)}
    [count] = counts  # both ways: the same layout each way
    frames = f"{count} CAN frame{'s' if count > 1 else ''}"
    return f"{frames} each way" if message.direction == BOTH_WAYS else frames


def _message_section(message: Message) -> list[str]:
    lines = [
        f"### {message.name} (0x{message.type_id:02X})",
        "",
        f"{message.description}",
        "",
        f"Direction: {message.direction}. Payload {message.payload_size} bytes, "
        f"{wire_len(message.payload_size)} bytes on the wire (worst case); "
        f"{_can_frame_count(message)} (see [{CAN_FRAMES_TITLE}](#{_anchor(CAN_FRAMES_TITLE)})).",
        "",
    ]
    if not message.fields:
        return [*lines, "Empty payload.", ""]
    rows = [
        [
            str(offset),
            f"`{f.name}`",
            f.wire,
            format_scale(f.scale),
            f.unit or "—",
            _format_range(f),
            f.description,
        ]
        for offset, f in message.field_offsets()
    ]
    header = ["offset", "field", "wire type", "scale", "unit", "range", "description"]
    return [*lines, *_table(header, rows), ""]


def _value_type_section(value_type: type[enum.Enum]) -> list[str]:
    title = _value_type_title(value_type)
    is_flag = issubclass(value_type, enum.Flag)
    paragraphs = (value_type.__doc__ or "").replace("``", "`").strip().split("\n\n")
    lines = [f"### {title}", ""]
    for paragraph in paragraphs:
        lines += [" ".join(line.strip() for line in paragraph.splitlines()), ""]
    header = ["bit mask" if is_flag else "code", "name", "meaning"]
    rows = []
    for member in value_type:
        value = f"0x{member.value:02X}" if is_flag else str(member.value)
        rows.append([value, f"`{member.name}`", MEMBER_DOCS[value_type][member.name]])
    note = ["Undefined bits are reserved: senders set them to 0, receivers ignore them.", ""]
    return [*lines, *_table(header, rows), "", *(note if is_flag else [])]


def _link_budget_section() -> list[str]:
    main = link_budget(115_200)
    lines = [
        "## Link budget",
        "",
        "Worst-case frame sizes on the wire (COBS overhead + delimiter), UART 8N1 "
        f"({main.bits_per_byte} bits per byte). Processing and turnaround time are not included, "
        "so the rates are upper bounds. Reproduce with `protocol.link_budget(baud)`.",
        "",
        f"- TELEMETRY: {main.telemetry_wire_bytes} bytes "
        f"= {main.telemetry_time_s * 1e3:.3f} ms at 115200 baud",
        f"- SET_DUTY: {main.set_duty_wire_bytes} bytes "
        f"= {main.set_duty_time_s * 1e3:.3f} ms at 115200 baud",
        f"- one exchange (SET_DUTY + TELEMETRY): {main.exchange_time_s * 1e3:.3f} ms",
        f"- lockstep (TELEMETRY after each SET_DUTY): at most "
        f"{main.lockstep_exchanges_per_s:.1f} exchanges/s, so a control rate of at most "
        f"{main.max_control_rate_hz:.1f} Hz; at 50 Hz the link is "
        f"{50 * main.exchange_time_s:.0%} busy",
        f"- full duplex streaming (both directions at once): at most "
        f"{main.full_duplex_exchanges_per_s:.1f} exchanges/s, limited by TELEMETRY",
        "",
    ]
    rows = []
    for baud in BUDGET_BAUDS:
        budget = link_budget(baud)
        rows.append(
            [
                str(baud),
                f"{budget.exchange_time_s * 1e3:.3f}",
                f"{budget.lockstep_exchanges_per_s:.1f}",
                f"{budget.full_duplex_exchanges_per_s:.1f}",
            ]
        )
    header = ["baud", "exchange ms", "lockstep exchanges/s", "full-duplex exchanges/s"]
    return [*lines, *_table(header, rows), ""]


def _hex_span(low: int, high: int) -> str:
    return f"0x{low:02X}" if low == high else f"0x{low:02X}–0x{high:02X}"


def _can_section() -> list[str]:
    node = DEFAULT_BOARD_NODE
    blocks: list[tuple[str, int, int]] = []  # (message, first function, last function)
    for segment in SEGMENTS:
        if blocks and blocks[-1][0] == segment.message:
            blocks[-1] = (segment.message, blocks[-1][1], segment.function)
        else:
            blocks.append((segment.message, segment.function, segment.function))
    priorities = ", ".join(f"{name} {_hex_span(low, high)}" for name, low, high in blocks)
    example = next(s for s in SEGMENTS if s.message == "SET_DUTY")
    lines = [
        "## CAN variant",
        "",
        "The same messages, fields and raw integers on classic CAN 2.0A frames (11-bit "
        f"identifiers, at most {CAN_MAX_DLC} data bytes); only the framing differs. CAN brings "
        "its own CRC-15, acknowledgement and retransmission, so there is no CRC, COBS or "
        "version byte: what a frame is comes from its identifier. `protocol/rover.dbc` "
        f"describes every frame and signal for board node {node} (`python -m protocol.dbc "
        "--node N` for another node), so any CAN tool decodes the traffic; `protocol.can` "
        "implements it (`encode_can`, `CanDecoder`).",
        "",
        "### Nodes and identifiers",
        "",
        f"- The host is node 0; the rover's boards are one node, `board_node` = 1 … "
        f"{MAX_BOARD_NODE} ({node} unless configured otherwise). A bus may carry several rovers "
        "or test benches, each with its own node number.",
        f"- Identifier = `function << {NODE_BITS} | board_node`, standard (11-bit) frames "
        "only. The 7-bit function code names the message, its direction and its segment, e.g. "
        f"{example.name} of node 3 is 0x{example.function:02X} << {NODE_BITS} | 3 = "
        f"0x{example.can_id(3):03X}.",
        "- CAN arbitration lets the lowest identifier through first, so function codes are in "
        f"priority order: {priorities}.",
        "- Host → board and board → host messages have their own function codes, so two nodes "
        "never send one identifier (which arbitration cannot resolve).",
        "",
        "### Segments",
        "",
        f"A message whose fields do not fit in {CAN_MAX_DLC} bytes is sent as a fixed sequence "
        "of frames (segments), in order, back to back, by one node. The first segment begins "
        f"with the sender's u16 `{SEQ}` (as in the serial header, +1 per message); the others "
        f"begin with `{SEQ_TAG}` = `{SEQ} & 0xFF`, so that a receiver can tell when segments of "
        "two messages got mixed after a loss. Fields are little-endian at the byte offsets "
        "below and never straddle two frames, so that the DBC file describes every signal. "
        "Segment identifiers increase along a message, so a controller sending its pending "
        "frames lowest identifier first keeps them in order; a sender therefore queues a "
        "message's first segment only after the previous message of that type has gone out.",
        "",
        "A receiver (`CanDecoder`) checks each frame, counting in brackets:",
        "",
        "1. extended, remote or error frame, or an identifier that is not one of its frames "
        "(another node, the other direction): ignored [`foreign_frames`]",
        "2. DLC ≠ the frame's: dropped, with the message it belongs to [`length_errors`]",
        "3. an exact repeat (identifier and data) of the frame just taken (CAN's one double "
        "reception: an error in the last bit of the end of frame makes the sender repeat a "
        "frame the receiver already took), whether that frame began, continued or completed "
        "a message or was a whole one: ignored, the message is delivered once "
        "[`duplicate_segments`, its bytes in `bytes_duplicate`]",
        "4. first segment: begins a message; one of the same type still incomplete is dropped "
        "[`incomplete_messages`]",
        "5. a later segment that is not the next one expected, whose `seq_tag` ≠ `seq & 0xFF`, "
        "or with no message begun: dropped, with the message so far [`stray_segments`]",
        "6. last segment: the message is assembled [`frames_ok`] and only then acted on",
        "",
        "Every partial message dropped counts in `incomplete_messages`, and its bytes add to "
        "`bytes_discarded`. Nothing is answered (no NACK): the seq of a broken message cannot "
        "be trusted. A receiver holds at most one incomplete message per type; whatever came "
        "before, the next intact message decodes. Every data byte received is accounted for: "
        "`bytes_rx` = `bytes_ok` (messages assembled) + `bytes_discarded` + the bytes of the "
        "message still incomplete + `bytes_duplicate` + `bytes_foreign`.",
        "",
        "### Watchdog and heartbeat",
        "",
        "- As on the serial link, only a complete SET_DUTY feeds the board's watchdog: a "
        "segment alone does not, and a SET_DUTY with a lost segment is dropped whole, so the "
        "duties applied never mix two control periods.",
        "- HEARTBEAT is a request/response pair (HOST_HEARTBEAT, BOARD_HEARTBEAT) for link "
        "liveness; it does not feed the watchdog. On a bus the CAN acknowledgement only says "
        "that some node received a frame, not that the board did: HEARTBEAT and TELEMETRY "
        "are the evidence that it is there.",
        "- Lockstep works unchanged: each complete SET_DUTY is answered by one TELEMETRY.",
        "",
        "### Cycle times",
        "",
        "- SET_DUTY (5 frames): once per control period, from the host; 10 ms by default "
        "(the DBC's cycle time), and at least once per watchdog timeout (0.25 s by default), "
        "else the board stops the wheels.",
        "- TELEMETRY (13 frames): with `telemetry_rate_hz` = 0 one per SET_DUTY, right after "
        "it; otherwise periodic at that rate (the emulated boards power up at 50 Hz in "
        "realtime), limited to what the bus carries (the budget below).",
        "- FAULT: once, when a fault latches. ACK / NACK: in answer to a request. CONFIGURE and "
        "IDENTIFY: when a host connects. HEARTBEAT: on the host's request.",
        "",
        f"### {CAN_FRAMES_TITLE}",
        "",
        f"Identifiers for board node {node}; for node N add N − {node}. Signals as `byte "
        "offset` `name`; their types, scales and ranges are the message's fields above.",
        "",
    ]
    rows = []
    for segment in SEGMENTS:
        signals = ", ".join(f"{offset} `{name}`" for offset, name in segment.offsets())
        rows.append([f"0x{segment.can_id(node):03X}", segment.name, segment.message,
                     segment.direction, f"{segment.index + 1}/{segment.count}",
                     str(segment.dlc), signals])
    header = ["id", "frame", "message", "direction", "segment", "DLC", "signals"]
    lines += [*_table(header, rows), ""]
    budget = can_budget()
    lines += [
        "### CAN budget",
        "",
        f"One SET_DUTY + TELEMETRY exchange is {budget.set_duty_frames} + "
        f"{budget.telemetry_frames} frames. A frame of DLC n takes 47 + 8n bits with the "
        "interframe space; bit stuffing adds up to ⌊(33 + 8n) / 4⌋ (worst case). The "
        "exchange is alone on the bus here: other nodes' traffic and processing time are "
        "not included, so the rates are upper bounds. Reproduce with "
        "`protocol.budget.can_budget(bitrate)`.",
        "",
    ]
    rows = []
    for bitrate in CAN_BITRATES:
        b = can_budget(bitrate)
        name = f"{bitrate // 10**6}M" if bitrate % 10**6 == 0 else f"{bitrate // 1000}k"
        rows.append([name, str(b.set_duty_frames + b.telemetry_frames),
                     str(b.exchange_bits), str(b.exchange_bits_worst),
                     f"{b.exchange_time_s * 1e3:.3f}", f"{b.exchange_time_worst_s * 1e3:.3f}",
                     f"{b.max_control_rate_hz:.1f}",
                     f"{b.exchange_time_worst_s * CAN_LOAD_RATE_HZ:.0%}"])
    header = ["bit/s", "frames", "bits", "bits, worst stuffing", "exchange ms",
              "exchange ms, worst", "max lockstep rate Hz, worst",
              f"bus load at {CAN_LOAD_RATE_HZ} Hz, worst"]
    return [*lines, *_table(header, rows), ""]


def render() -> str:
    """The full text of SPEC.md."""
    crc_check = crc16(b"123456789")
    summary_rows = [
        [
            f"0x{m.type_id:02X}",
            f"[{m.name}](#{_anchor(f'{m.name} (0x{m.type_id:02X})')})",
            m.direction,
            str(m.payload_size),
            str(wire_len(m.payload_size)),
        ]
        for m in MESSAGE_LIST
    ]
    lines = [
        "# rover-hil wire protocol",
        "",
        "<!-- Generated by `python -m protocol.spec` from protocol/messages.py. Do not edit:",
        "     change the definitions and regenerate; a test fails if this file drifts. -->",
        "",
        f"Protocol version **{PROTOCOL_VERSION}**. Shared by the host station (`rover_hil`) and "
        "the on-board CPU boards (`firmware_sim` and real firmware). Test vectors: "
        "`protocol/vectors.json` (`python -m protocol.vectors`).",
        "",
        "## Conventions",
        "",
        "- All multi-byte integers are little-endian, two's complement when signed.",
        "- A scaled field carries `raw = round(value / scale)` (round half to even) and decodes "
        "to `raw × scale`. Values are SI; `unit` names the unit, `1` is dimensionless.",
        "- Encoders reject values outside `range` (clamping is the firmware's job, not the "
        "codec's); decoders accept any raw value.",
        f"- Per-wheel fields end in the wheel position, in this order: "
        f"{', '.join(f'`{w}`' for w in WHEELS)} (front/rear, left/right; the paper's wheels "
        "1-4).",
        "",
        "## Framing",
        "",
        "Frame before stuffing:",
        "",
        *_table(
            ["offset", "size", "field", "notes"],
            [
                ["0", "1", "version", f"u8, {PROTOCOL_VERSION} for this spec"],
                ["1", "1", "type", "u8 message type id, see the summary below"],
                [
                    "2",
                    "2",
                    "seq",
                    f"u16, +1 per frame sent, wraps {SEQ_MODULUS - 1} → 0; each sender has "
                    "its own counter",
                ],
                [str(HEADER_SIZE), "N", "payload", "fixed size N per message type"],
                [f"{HEADER_SIZE}+N", "2", "crc", "u16 CRC over bytes 0 … 3+N"],
            ],
        ),
        "",
        f"- **CRC**: CRC-16/CCITT-FALSE: polynomial 0x1021, init 0x{CRC_INIT:04X}, not "
        f"reflected, xorout 0x0000; check value over `123456789` = 0x{crc_check:04X} "
        "(Python: `binascii.crc_hqx(data, 0xFFFF)`). Sent little-endian.",
        f"- **Stuffing**: the frame is COBS-encoded and followed by one 0x{DELIMITER[0]:02X} "
        "delimiter. Senders send the delimiter after each frame only; receivers ignore "
        "empty frames, so a sender may send an extra 0x00 first (after power-up or an "
        "idle gap) to flush a receiver's half-received garbage.",
        f"- **Lengths**: frame before stuffing {MIN_FRAME_LEN} … {MAX_FRAME_LEN} bytes "
        f"(payload ≤ {MAX_PAYLOAD_LEN}); stuffed ≤ {MAX_STUFFED_LEN}; on the wire ≤ "
        f"{MAX_WIRE_LEN} with the delimiter. Encoders refuse longer frames.",
        "- **Sequence numbers**: u16 so that gaps stay countable through dropouts of several "
        "seconds (a u8 wraps every 2.56 s at 100 Hz). A backward jump of more than half the "
        "range is read as a sender restart.",
        "",
        "Receivers check, in this order, and count-and-skip on the first failure "
        "(the `FrameDecoder` counter in brackets), then resume at the next 0x00:",
        "",
        f"1. more than {MAX_STUFFED_LEN} bytes without a delimiter [`oversize_frames`]; the "
        "rest up to the next 0x00 is dropped without buffering",
        f"2. COBS decode fails, or fewer than {MIN_FRAME_LEN} bytes [`framing_errors`]",
        "3. CRC mismatch [`crc_errors`]",
        f"4. version ≠ {PROTOCOL_VERSION} [`version_errors`]",
        "5. unknown type id [`unknown_type`]",
        "6. payload size ≠ the type's [`length_errors`]",
        "",
        "All bytes of a skipped frame, its delimiter included, add to `bytes_discarded`. "
        "A receiver that starts listening while the other side streams (a host opening the "
        "port) may first get the tail of a frame: the host counts a first piece that does "
        "not decode as `joined_mid_frame`, not as an error.",
        "",
        "## Exchanges",
        "",
        "- SET_DUTY feeds the board's watchdog; no answer unless it is rejected (NACK). With "
        "`telemetry_rate_hz = 0` (lockstep) the board answers each SET_DUTY with one "
        "TELEMETRY carrying the same `cycle`; otherwise TELEMETRY streams at the set rate and "
        "`cycle` names the last SET_DUTY applied.",
        "- CONFIGURE is answered by ACK or NACK; IDENTIFY_REQUEST by IDENTIFY_RESPONSE.",
        "- NACK answers an intact frame (good CRC) that cannot be acted on; frames with a bad "
        "CRC are never answered, since their seq and type cannot be trusted.",
        "- FAULT is sent once when a fault latches; driver status bits in TELEMETRY show "
        "whether it persists.",
        "",
        "## Messages",
        "",
        *_table(["id", "message", "direction", "payload bytes", "wire bytes"], summary_rows),
        "",
    ]
    for message in MESSAGE_LIST:
        lines += _message_section(message)
    lines += ["## Enumerations and bit fields", ""]
    for value_type in VALUE_TYPES:
        lines += _value_type_section(value_type)
    lines += _link_budget_section()
    lines += _can_section()
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    return generated_file_main("python -m protocol.spec", __doc__, SPEC_PATH, render, argv)


if __name__ == "__main__":
    raise SystemExit(main())
