"""Error classes of the wheel model; each message is one sentence naming the problem."""

from __future__ import annotations


class WheelModelError(ValueError):
    """A wheel model that cannot be built or read."""


class ParameterError(WheelModelError):
    """A parameter set or file that cannot be used; the message names the problem."""


class ModelFileError(WheelModelError):
    """A ``model.json`` that cannot be read back into a wheel model."""


class EffectError(WheelModelError):
    """An unknown effect name or an unusable effect value."""


__all__ = ["EffectError", "ModelFileError", "ParameterError", "WheelModelError"]
