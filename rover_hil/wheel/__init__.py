"""The wheel–soil model as a library: parameters, the compiled kernel, effects, models.

- `parameters`: soil and wheel parameter sets (the paper's dry sand), TOML files.
- `options`: how each open point of the printed equations is read.
- `kernel`: eqs. (2)–(14), compiled (numba); `evaluate`: the kernel on arrays.
- `effects`: the library of named effects, each one implementation for both.
- `model`: `WheelModel` (parameters + options + effects) and ``model.json``.
- `slip` (eq. 1), `sinkage` (the Fig. 5 lag), `motor` (the wheels' gearmotors).

Nothing is imported here: ``rover_hil.wheel.slip`` must not load the compiled kernel.
"""
