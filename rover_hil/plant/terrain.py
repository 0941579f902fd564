"""Terrain as two height profiles, one under each wheel track, and the specs that name one.

Every terrain — flat, a constant slope, a smooth hump under one side, a user's
piecewise profile — is stored the same way: heights sampled against x for the left and
the right track, linearly interpolated and held level beyond the ends. One
representation keeps the rover's compiled step free of Python callbacks.

A terrain spec is a plain dict, ``{"kind": "slope", "angle_deg": 4.3, "start_x_m": 1.1}``:
what a scenario's ``[terrain]`` table holds, what the boards hand the plant process (as
JSON), and what `terrain_from_spec` builds. `parse_terrain` reads the short forms of a
command line (``flat``, ``slope:ANGLE_DEG[:START_X_M]``, ``hump[:HEIGHT_M[:SIDE]]``).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass

import numpy as np

from rover_hil import checks

_HUMP_SAMPLES_PER_M = 200  # 5 mm spacing: interpolation error < 1e-5 m on the hump
# Bounds on what a spec may ask for, checked before anything is allocated: a run of the
# longest scenario (3600 s) covers well under a kilometre.
MAX_EXTENT_M = 100_000.0    # every x and length
MAX_HUMP_LENGTH_M = 1_000.0  # 200 001 samples
MAX_HEIGHT_M = 1_000.0      # every z and hump height
MAX_POINTS = 100_000        # of a piecewise profile


class TerrainError(ValueError):
    pass


@dataclass(frozen=True)
class Terrain:
    name: str
    x_m: np.ndarray
    left_z_m: np.ndarray
    right_z_m: np.ndarray

    def __post_init__(self):
        x = np.asarray(self.x_m, dtype=float)
        if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)) or np.any(np.diff(x) <= 0):
            raise TerrainError(f"terrain '{self.name}': x must be strictly increasing, 2+ points")
        for side in ("left_z_m", "right_z_m"):
            z = np.asarray(getattr(self, side), dtype=float)
            if z.shape != x.shape or not np.all(np.isfinite(z)):
                raise TerrainError(f"terrain '{self.name}': {side} must be finite, one per x")

    def height_m(self, x_m, side: str = "left"):
        z = self.left_z_m if side == "left" else self.right_z_m
        return np.interp(x_m, self.x_m, z)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.ascontiguousarray(self.x_m, dtype=float),
                np.ascontiguousarray(self.left_z_m, dtype=float),
                np.ascontiguousarray(self.right_z_m, dtype=float))


def _length(value, name: str, high: float = MAX_EXTENT_M) -> float:
    return checks.positive(value, f"terrain {name}", TerrainError, high=high, unit="m")


def _position(value, name: str) -> float:
    return checks.number(value, f"terrain {name}", TerrainError, low=-MAX_EXTENT_M,
                         high=MAX_EXTENT_M, unit="m")


def flat(length_m: float = 1000.0) -> Terrain:
    length_m = _length(length_m, "length_m")
    x = np.array([-length_m, length_m])
    return Terrain("flat", x, np.zeros(2), np.zeros(2))


def slope(angle_deg: float, start_x_m: float = 0.0, length_m: float = 1000.0) -> Terrain:
    """Level ground up to ``start_x_m``, then a constant slope (uphill for angle > 0)."""
    angle_deg = checks.number(angle_deg, "slope angle_deg", TerrainError, low=-60.0,
                              high=60.0, low_open=True, high_open=True, unit="°")
    start_x_m, length_m = _position(start_x_m, "start_x_m"), _length(length_m, "length_m")
    x = np.array([min(-length_m, start_x_m - 1.0), start_x_m, start_x_m + length_m])
    z = np.array([0.0, 0.0, length_m * math.tan(math.radians(angle_deg))])
    return Terrain(f"slope-{angle_deg:g}deg", x, z, z.copy())


def hump(height_m: float = 0.2, length_m: float = 2.0, center_x_m: float = 6.0,
         side: str = "left", extent_m: float = 1000.0) -> Terrain:
    """A raised-cosine hump under one wheel track; the default is taller than the
    paper's 0.18 m wheel diameter, as in its Fig. 9."""
    checks.text(side, "hump side", TerrainError, choices=("left", "right"))
    height_m = checks.positive(height_m, "hump height_m", TerrainError, high=MAX_HEIGHT_M,
                               unit="m")
    length_m = _length(length_m, "hump length_m", high=MAX_HUMP_LENGTH_M)
    center_x_m, extent_m = _position(center_x_m, "center_x_m"), _length(extent_m, "extent_m")
    if not -extent_m < center_x_m - length_m / 2 < center_x_m + length_m / 2 < extent_m:
        raise TerrainError(f"the hump ({center_x_m:g} ± {length_m / 2:g} m) must lie inside "
                           f"the terrain's ±{extent_m:g} m")
    bump_x = np.linspace(center_x_m - length_m / 2, center_x_m + length_m / 2,
                         int(length_m * _HUMP_SAMPLES_PER_M) + 1)
    bump_z = 0.5 * height_m * (1.0 + np.cos(2 * np.pi * (bump_x - center_x_m) / length_m))
    x = np.concatenate(([-extent_m], bump_x, [extent_m]))
    z = np.concatenate(([0.0], bump_z, [0.0]))
    zero = np.zeros_like(z)
    left, right = (z, zero) if side == "left" else (zero, z)
    return Terrain(f"hump-{side}", x, left, right)


def piecewise(points_x_m, left_z_m, right_z_m=None, name: str = "piecewise") -> Terrain:
    """A user profile: heights at given x, linearly joined; one list for both tracks
    unless ``right_z_m`` is given."""
    def profile(values, label, bound):
        return np.array(checks.numbers(values, f"piecewise terrain {label}", TerrainError,
                                       max_items=MAX_POINTS, low=-bound, high=bound, unit="m"))
    x = profile(points_x_m, "x_m", MAX_EXTENT_M)
    left = profile(left_z_m, "z_m", MAX_HEIGHT_M)
    right = left.copy() if right_z_m is None else profile(right_z_m, "right_z_m", MAX_HEIGHT_M)
    return Terrain(name, x, left, right)


def _piecewise_spec(x_m, z_m=None, left_z_m=None, right_z_m=None) -> Terrain:
    if z_m is not None and (left_z_m is not None or right_z_m is not None):
        raise ValueError("give z_m for both tracks, or left_z_m and right_z_m")
    left = z_m if z_m is not None else left_z_m
    if left is None:
        raise ValueError("piecewise terrain needs z_m (or left_z_m and right_z_m)")
    return piecewise(x_m, left, right_z_m, name="piecewise")


KINDS = {"flat": flat, "slope": slope, "hump": hump, "piecewise": _piecewise_spec}


def terrain_from_spec(spec: dict) -> Terrain:
    """The terrain a spec describes; `TerrainError` names what is wrong with it."""
    if not isinstance(spec, dict) or "kind" not in spec:
        raise TerrainError(f"terrain needs a kind ({', '.join(KINDS)})")
    values = dict(checks.table(spec, "terrain", TerrainError))
    kind = values.pop("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise TerrainError(f"unknown terrain kind {checks.shown(kind)}; use one of "
                           f"{', '.join(KINDS)}")
    allowed = set(inspect.signature(KINDS[kind]).parameters)
    extra = sorted(set(values) - allowed)
    if extra:
        raise TerrainError(f"terrain kind {kind!r} takes {', '.join(sorted(allowed))}; "
                           f"not {', '.join(extra)}")
    try:
        return KINDS[kind](**values)
    except TerrainError:
        raise
    except (TypeError, ValueError) as exc:
        raise TerrainError(f"terrain: {exc}") from None


def parse_terrain(text: str) -> dict:
    """The spec of ``flat``, ``slope:ANGLE_DEG[:START_X_M]``, ``hump[:HEIGHT_M[:SIDE]]``."""
    name, *args = text.split(":")
    try:
        if name == "flat" and not args:
            return {"kind": "flat"}
        if name == "slope" and 1 <= len(args) <= 2:
            spec = {"kind": "slope", "angle_deg": float(args[0])}
            if len(args) > 1:
                spec["start_x_m"] = float(args[1])
            return spec
        if name == "hump" and len(args) <= 2:
            spec = {"kind": "hump"}
            if args:
                spec["height_m"] = float(args[0])
            if len(args) > 1:
                spec["side"] = args[1]
            return spec
    except ValueError as exc:
        raise TerrainError(f"terrain {checks.shown(text)}: {exc}") from None
    raise TerrainError(f"unknown terrain {checks.shown(text)}: use flat, "
                       "slope:ANGLE_DEG[:START_X_M] or hump[:HEIGHT_M[:SIDE]]")
