"""Where the wheel model and measurements disagree, which named effect is missing, and how
much the gap shrinks once it is in.

- :mod:`.dataset`: reading steady-state single-wheel measurements (CSV, mapped columns).
- :mod:`.effects`: the library of named, physically grounded effects.
- :mod:`.model`: :class:`WheelModel`, the wheel model with effects, and ``model.json``.
- :mod:`.calibrate`: bounded weighted least squares with uncertainties.
- :mod:`.noise`, :mod:`.diagnostics`: noise, lack of fit, cross-validation, localisation.
- :mod:`.workflow`: the whole procedure; :mod:`.report`: its files.
"""

from rover_hil.wheel.effects import LIBRARY, get_effect
from rover_hil.wheel.errors import EffectError, ModelFileError
from rover_hil.wheel.model import WheelModel, load_model

from .dataset import Dataset, load_dataset
from .errors import DataError, DiscrepancyError
from .workflow import DiscrepancyResult, Settings, run_discrepancy

__all__ = [
    "LIBRARY", "DataError", "Dataset", "DiscrepancyError", "DiscrepancyResult", "EffectError",
    "ModelFileError", "Settings", "WheelModel", "get_effect", "load_dataset", "load_model",
    "run_discrepancy",
]
