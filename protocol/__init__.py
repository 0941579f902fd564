"""rover-hil wire protocol: message definitions, framing and codec (pure: no I/O, no threads).

Shared by the host station (`rover_hil`) and the emulated boards (`firmware_sim`). The
message table in `protocol.messages` is the single source of truth; `SPEC.md` and
`vectors.json` are generated from it (`python -m protocol.spec`, `python -m protocol.vectors`),
and so is the CAN mapping (`protocol.can`) with its DBC file (`python -m protocol.dbc`).

    >>> from protocol import encode, FrameDecoder
    >>> wire = encode("HEARTBEAT", {"time_s": 1.5}, seq=7)
    >>> [(f.msg_type, f.seq, f.fields) for f in FrameDecoder().feed(wire)]
    [('HEARTBEAT', 7, {'time_s': 1.5})]
"""


from .budget import CanBudget, LinkBudget, can_budget, link_budget
from .can import CanDecoder, encode_can, encode_can_message
from .codec import (
    Frame,
    FrameError,
    decode,
    decode_raw_values,
    encode,
    encode_message,
    encode_payload,
)
from .framing import (
    MAX_FRAME_LEN,
    MAX_PAYLOAD_LEN,
    MAX_STUFFED_LEN,
    MAX_WIRE_LEN,
    PROTOCOL_VERSION,
    SEQ_MODULUS,
)
from .messages import (
    ACCEL_FIELDS,
    CURRENT_FIELDS,
    DRIVER_STATUS_FIELDS,
    DUTY_FIELDS,
    ENCODER_COUNT_FIELDS,
    GYRO_FIELDS,
    MESSAGES,
    MESSAGES_BY_ID,
    OMEGA_FIELDS,
    STEER_ANGLE_FIELDS,
    STEER_SETPOINT_FIELDS,
    WHEELS,
    DriverStatus,
    ErrorCode,
    ExternalVelocityFlags,
    FaultFlags,
    Field,
    Message,
    WheelMask,
    wheel_field_names,
)
from .stream import COUNTERS, FrameDecoder, SequenceTracker

__all__ = [
    "ACCEL_FIELDS",
    "COUNTERS",
    "CURRENT_FIELDS",
    "DRIVER_STATUS_FIELDS",
    "DUTY_FIELDS",
    "ENCODER_COUNT_FIELDS",
    "GYRO_FIELDS",
    "OMEGA_FIELDS",
    "STEER_ANGLE_FIELDS",
    "STEER_SETPOINT_FIELDS",
    "CanBudget",
    "CanDecoder",
    "can_budget",
    "decode_raw_values",
    "encode_can",
    "encode_can_message",
    "encode_message",
    "MAX_FRAME_LEN",
    "MAX_PAYLOAD_LEN",
    "MAX_STUFFED_LEN",
    "MAX_WIRE_LEN",
    "MESSAGES",
    "MESSAGES_BY_ID",
    "PROTOCOL_VERSION",
    "SEQ_MODULUS",
    "WHEELS",
    "wheel_field_names",
    "DriverStatus",
    "ErrorCode",
    "ExternalVelocityFlags",
    "FaultFlags",
    "Field",
    "Frame",
    "FrameDecoder",
    "FrameError",
    "LinkBudget",
    "Message",
    "SequenceTracker",
    "WheelMask",
    "decode",
    "encode",
    "encode_payload",
    "link_budget",
]
