"""Where the wheel model and measurements disagree, which named effect is missing, and how
much the gap shrinks once it is in.

- :mod:`.dataset`: reading steady-state single-wheel measurements (CSV, mapped columns).
- :mod:`.parameters`, :mod:`.calibrate`: the free parameters; bounded weighted least
  squares with uncertainties.
- :mod:`.noise`, :mod:`.diagnostics`, :mod:`.holdout`: noise, lack of fit,
  cross-validation, localisation; held-out comparisons judged against their spread.
- :mod:`.thresholds`: every threshold the workflow decides by, with its source.
- :mod:`.workflow`: the whole procedure, run as phases: :mod:`.baseline` (calibrate),
  :mod:`.detect`, :mod:`.naming` (with :mod:`.candidates` and :mod:`.ambiguity`),
  :mod:`.verdict`; its :mod:`.settings` and its outcome, :mod:`.result`.
- :mod:`.report`, :mod:`.plots`: its files; :mod:`.selftest` on :mod:`.synthetic` data.

The wheel model (:class:`WheelModel`, ``model.json``) and the library of named effects
come from :mod:`rover_hil.wheel`.
"""

from .dataset import Dataset, load_dataset
from .errors import DataError, DiscrepancyError
from .workflow import DiscrepancyResult, Settings, run_discrepancy

__all__ = ["DataError", "Dataset", "DiscrepancyError", "DiscrepancyResult", "Settings",
           "load_dataset", "run_discrepancy"]
