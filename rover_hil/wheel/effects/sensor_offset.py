"""Sensor offsets: a constant zero error of a test-bed channel.

Model form: a systematic offset of an instrument reading, y_read = y + b0 (the additive
systematic effect of the GUM, JCGM 100:2008 §3.2.3), as left by a load cell or a
laser/potentiometer sinkage gauge zeroed in a different state than the test runs in.
They change what the instrument reads, not the physics; ``WheelModel.physical()`` drops
them. The sinkage offset is carried in the static part of the sinkage so that the
kinetic part keeps its own time history in a dynamic run.
"""

from __future__ import annotations

from dataclasses import dataclass

from .base import Effect


@dataclass(frozen=True)
class SensorOffset(Effect):
    output_field: str = "drawbar_pull_N"

    def to_reading(self, value, outputs):
        return dict(outputs, **{self.output_field: outputs[self.output_field] + value})


_GUM = "JCGM 100:2008 (GUM) §3.2.3, additive systematic effect of an instrument"

DP_SENSOR_OFFSET = SensorOffset(
    output_field="drawbar_pull_N",
    name="dp_sensor_offset",
    parameter="dp_offset_N",
    unit="N",
    default=0.0,
    range=(-5.0, 5.0),
    channels=("drawbar_pull_N",),
    description="Zero error of the drawbar-pull load cell, added to the reading.",
    source=_GUM,
    scope="instrument",
)

SINKAGE_SENSOR_OFFSET = SensorOffset(
    output_field="sinkage_static_m",
    name="sinkage_sensor_offset",
    parameter="sinkage_offset_m",
    unit="m",
    default=0.0,
    range=(-0.02, 0.02),
    channels=("sinkage_m",),
    description="Zero error of the sinkage gauge (reference surface set off the soil "
                "level), added to the reading.",
    source=_GUM,
    scope="instrument",
)

TORQUE_SENSOR_OFFSET = SensorOffset(
    output_field="torque_Nm",
    name="torque_sensor_offset",
    parameter="torque_offset_Nm",
    unit="N·m",
    default=0.0,
    range=(-0.5, 0.5),
    channels=("torque_Nm",),
    description="Zero error of the wheel torque reading (sensor zero or drive-train "
                "friction counted in the reading), added to it.",
    source=_GUM,
    scope="instrument",
)
