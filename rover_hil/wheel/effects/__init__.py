"""The library of named effects a wheel model can switch on.

Each effect has one main parameter, a neutral ``default`` at which it is absent and a
physically plausible ``range``; see each module for its model form and source. The
physical ones reach the kernel through `kernel_terms`, which the array evaluation
(`rover_hil.wheel.model.WheelModel.evaluate`) and the rover's step both call.
"""

from __future__ import annotations

from collections.abc import Iterator

from rover_hil import checks
from rover_hil.wheel.errors import EffectError
from rover_hil.wheel.options import ModelOptions
from rover_hil.wheel.parameters import ParameterSet

from .base import Effect, KernelTerms
from .bulldozing import BULLDOZING
from .exit_angle import EXIT_ANGLE
from .grouser import GROUSER
from .sensor_offset import DP_SENSOR_OFFSET, SINKAGE_SENSOR_OFFSET, TORQUE_SENSOR_OFFSET
from .slip_sinkage import SLIP_SINKAGE

LIBRARY: dict[str, Effect] = {
    effect.name: effect
    for effect in (
        GROUSER,
        SLIP_SINKAGE,
        BULLDOZING,
        EXIT_ANGLE,
        DP_SENSOR_OFFSET,
        SINKAGE_SENSOR_OFFSET,
        TORQUE_SENSOR_OFFSET,
    )
}
PHYSICAL_EFFECTS = tuple(name for name, effect in LIBRARY.items() if not effect.is_sensor)
INSTRUMENT_EFFECTS = tuple(name for name, effect in LIBRARY.items() if effect.is_sensor)


def get_effect(name: str) -> Effect:
    try:
        return LIBRARY[name]
    except KeyError:
        raise EffectError(
            f"unknown effect '{name}'; known effects: {', '.join(LIBRARY)}"
        ) from None


def checked_effects(effects, lookup=get_effect) -> Iterator[tuple[Effect, float]]:
    """The effect (by ``lookup``) and value of each ``(name, value)``, in order, each as it
    passes; `EffectError` for an unknown name, a value the effect refuses or a name given
    more than once."""
    seen = set()
    for name, value in effects:
        effect = lookup(checks.text(name, "an effect's name", EffectError))
        value = checks.number(value, f"effect {name}", EffectError)
        effect.check_value(value)
        if name in seen:
            raise EffectError(f"effect {name} is given more than once")
        seen.add(name)
        yield effect, value


def _physical_effect(name: str) -> Effect:
    """The library effect ``name``, named for the plant's step if it has none."""
    if name not in LIBRARY:
        raise EffectError(f"effect {name!r} has no plant mapping; the plant runs "
                          f"{', '.join(PHYSICAL_EFFECTS)}")
    return LIBRARY[name]


def kernel_terms(parameters: ParameterSet, options: ModelOptions, effects=()) -> KernelTerms:
    """The kernel arguments for ``(name, value)`` physical effects, applied in order.
    Instrument effects (sensor offsets) are not physics and are refused: pass
    ``WheelModel.physical().effects``."""
    terms = KernelTerms.neutral(parameters)
    for effect, value in checked_effects(effects, _physical_effect):
        terms = effect.to_kernel(value, terms, parameters, options)
    return terms


__all__ = ["INSTRUMENT_EFFECTS", "LIBRARY", "PHYSICAL_EFFECTS", "Effect", "KernelTerms",
           "checked_effects", "get_effect", "kernel_terms"]
