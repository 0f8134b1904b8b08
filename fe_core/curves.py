"""The healing sigmoid, the time to heal and the first crossing of a level (numpy only).

Every layer summarises a callus-stiffness curve Kc(t) (% of intact) the same way:

    Kc(t) = a / (1 + exp(-(t - t0) / b))

with ``a`` the plateau (% of intact), ``t0`` the half-rise day and ``b`` the rise time (days)
[paper: Wehner et al. 2014, PLoS One 9:e115695, Eq. 4; the exact form is assumed from the
parameter names]. The time to heal is the day on which Kc reaches 90 % of intact [paper]: on the
sigmoid ``t_H = t0 - b ln(a / 90 - 1)`` for ``a > 90`` (:func:`time_to_heal`), on a sampled curve
the first crossing by linear interpolation (:func:`first_crossing`).

This module sits below the simulator (``fe_core``), the dataset (``training_data``) and the
surrogate's query path, and imports nothing but numpy.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - annotations only (numpy.typing costs the query path ~1 ms)
    from numpy.typing import ArrayLike

__all__ = [
    "HEALED_LEVEL_PERCENT",
    "SIGMOID_BOUNDS",
    "first_crossing",
    "logistic",
    "sigmoid",
    "sigmoid_jacobian",
    "time_to_heal",
]

#: Kc level (% of intact) that defines "healed" [paper].
HEALED_LEVEL_PERCENT = 90.0

#: Bounds of the sigmoid fit's (a, b, t0): a in % of intact, b and t0 in days [assume: wide
#: enough for every simulated curve; the fit's bounds, not a model parameter].
SIGMOID_BOUNDS: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
    (0.0, 300.0),
    (0.05, 100.0),
    (-50.0, 500.0),
)


def logistic(u: ArrayLike) -> np.ndarray:
    """1 / (1 + exp(−u)), without overflow warnings for large |u|."""
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(u, dtype=float)))


def _parameters(a: ArrayLike, b: ArrayLike, t0: ArrayLike) -> tuple[np.ndarray, ...]:
    """(a, b, t0) as arrays; with a trailing day axis unless all three are scalars."""
    params = tuple(np.asarray(v, dtype=float) for v in (a, b, t0))
    if all(p.ndim == 0 for p in params):
        return params
    return tuple(p[..., None] for p in params)


def sigmoid(days: ArrayLike, a: ArrayLike, b: ArrayLike, t0: ArrayLike) -> np.ndarray:
    """Kc(t) = a / (1 + exp(−(t − t0)/b)) for each scenario and day.

    Parameters
    ----------
    days : array_like, shape (T,) (or a scalar)
    a, b, t0 : array_like, shape (m,), or scalars
        Plateau (% of intact), rise time (days), half-rise day.

    Returns
    -------
    ndarray
        Shape (m, T) for parameter arrays, the shape of ``days`` for scalar parameters.
    """
    a, b, t0 = _parameters(a, b, t0)
    return a * logistic((np.asarray(days, dtype=float) - t0) / b)


def sigmoid_jacobian(
    days: ArrayLike, a: ArrayLike, b: ArrayLike, t0: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Kc(t) and its partial derivatives with respect to a, b and t0.

    Returns
    -------
    kc, dkc_da, dkc_db, dkc_dt0 : ndarray, shape (m, T)
    """
    a, b, t0 = (np.asarray(v, dtype=float)[..., None] for v in (a, b, t0))
    u = (np.asarray(days, dtype=float) - t0) / b
    s = logistic(u)
    slope = a * s * (1.0 - s) / b  # dKc/dt
    return a * s, s, -slope * u, -slope


def time_to_heal(
    a: ArrayLike,
    b: ArrayLike,
    t0: ArrayLike,
    level: float = HEALED_LEVEL_PERCENT,
    *,
    earliest_day: float | None = None,
    horizon_day: float = math.inf,
) -> np.ndarray:
    """Day on which the sigmoid reaches ``level`` % of intact: ``t0 − b·ln(a/level − 1)``.

    Parameters
    ----------
    a, b, t0 : array_like
        Sigmoid parameters (see :func:`sigmoid`), broadcast together.
    level : float
        Stiffness level in % of intact (default 90 [paper]).
    earliest_day : float, optional
        Days before it are raised to it (the surrogate reports 0 for a curve already above the
        level at day 0); None (default): the formula's day, also a negative one.
    horizon_day : float
        Days after it are NaN ("not within the horizon"); default: no limit.

    Returns
    -------
    ndarray
        The day (0-d for scalar inputs); NaN where ``a <= level`` (never reached), where a
        parameter is not finite, or beyond ``horizon_day``.
    """
    a, b, t0 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, b, t0)))
    reaches = np.isfinite(a) & np.isfinite(b) & np.isfinite(t0) & (a > level)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = t0 - b * np.log(a / level - 1.0)
    if earliest_day is not None:
        t = np.maximum(t, earliest_day)
    t = np.where(reaches, t, np.nan)
    return np.where(t <= horizon_day, t, np.nan)


def first_crossing(days: ArrayLike, curves: ArrayLike, level: float) -> np.ndarray:
    """First day on which each curve reaches ``level`` (linear interpolation), NaN if never.

    A curve that starts at or above the level crosses on the first day.

    Parameters
    ----------
    days : array_like, shape (T,), increasing
    curves : array_like, shape (m, T) or (T,)
    level : float

    Returns
    -------
    ndarray, shape (m,) (or a 0-d array for a 1-D ``curves``)
    """
    days = np.asarray(days, dtype=float)
    curves = np.asarray(curves, dtype=float)
    single = curves.ndim == 1
    curves = np.atleast_2d(curves)
    if curves.shape[0] == 1:  # one curve (a single query): the same arithmetic in Python floats
        t = _first_crossing_one(days, curves[0], level)
        return np.float64(t) if single else np.array([t])
    above = curves >= level
    has = above.any(axis=1)
    i = np.argmax(above, axis=1)
    i0 = np.maximum(i - 1, 0)
    rows = np.arange(curves.shape[0])
    k0, k1 = curves[rows, i0], curves[rows, i]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(i > 0, (level - k0) / (k1 - k0), 0.0)
    t = days[i0] + frac * (days[i] - days[i0])
    t = np.where(has, t, np.nan)
    return t[0] if single else t


def _first_crossing_one(days: np.ndarray, curve: np.ndarray, level: float) -> float:
    """:func:`first_crossing` of one curve: the same operations on the same float64 values
    (IEEE arithmetic, so the same result), without the array bookkeeping of many curves."""
    above = curve >= level
    if not above.any():
        return math.nan
    i = int(np.argmax(above))
    if i == 0:
        return float(days[0]) + 0.0  # days[0] + 0·(days[0] − days[0]), as for many curves
    d0, d1, k0, k1 = float(days[i - 1]), float(days[i]), float(curve[i - 1]), float(curve[i])
    return d0 + (level - k0) / (k1 - k0) * (d1 - d0)
