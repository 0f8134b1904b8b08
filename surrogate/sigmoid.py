"""The healing sigmoid Kc(t) = a / (1 + exp(−(t − t0)/b)) and its derived quantities (numpy only).

docs/MODEL.md §10: a in % of intact, t0 and b in days; time to heal t_H is the day on which Kc
reaches 90 % of intact, t_H = t0 − b·ln(a/90 − 1) for a > 90.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "HEAL_LEVEL_PERCENT",
    "logistic",
    "sigmoid_curve",
    "sigmoid_jacobian",
    "t_heal_sigmoid",
    "first_crossing",
]

#: Kc level (% of intact) that defines "healed" [paper].
HEAL_LEVEL_PERCENT = 90.0


def logistic(u: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(−u)), without overflow warnings for large |u|."""
    return 0.5 * (1.0 + np.tanh(0.5 * u))


def sigmoid_curve(days: np.ndarray, a: np.ndarray, b: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """Kc(t) for each scenario and day.

    Parameters
    ----------
    days : ndarray, shape (T,)
    a, b, t0 : ndarray, shape (m,) or scalars

    Returns
    -------
    ndarray, shape (m, T) (or (T,) for scalar parameters)
    """
    a, b, t0 = (np.asarray(v, dtype=float)[..., None] for v in (a, b, t0))
    return a * logistic((np.asarray(days, dtype=float) - t0) / b)


def sigmoid_jacobian(
    days: np.ndarray, a: np.ndarray, b: np.ndarray, t0: np.ndarray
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


def t_heal_sigmoid(
    a: np.ndarray,
    b: np.ndarray,
    t0: np.ndarray,
    level: float = HEAL_LEVEL_PERCENT,
    horizon: float = np.inf,
) -> np.ndarray:
    """Day on which the sigmoid reaches ``level``: t0 − b·ln(a/level − 1), clipped at 0.

    NaN where a ≤ level (never) or where the day lies beyond ``horizon``.
    """
    a, b, t0 = (np.asarray(v, dtype=float) for v in (a, b, t0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = t0 - b * np.log(a / level - 1.0)
    t = np.where(a > level, np.maximum(t, 0.0), np.nan)
    return np.where(t <= horizon, t, np.nan)


def first_crossing(days: np.ndarray, curves: np.ndarray, level: float) -> np.ndarray:
    """First day on which each curve reaches ``level`` (linear interpolation), NaN if never.

    Parameters
    ----------
    days : ndarray, shape (T,), increasing
    curves : ndarray, shape (m, T) or (T,)
    level : float

    Returns
    -------
    ndarray, shape (m,) (or a 0-d array for a 1-D ``curves``)
    """
    days = np.asarray(days, dtype=float)
    curves = np.asarray(curves, dtype=float)
    single = curves.ndim == 1
    curves = np.atleast_2d(curves)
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
