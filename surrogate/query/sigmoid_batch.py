"""Sigmoid fits of many curves at once, in numpy (the query path's version of the dataset's fit).

The training data summarise each FE curve by the least-squares sigmoid
Kc(t) = a / (1 + exp(−(t − t0)/b)) within bounds (:func:`ratheal.training_data.fitting.fit_sigmoid`,
SciPy's trust-region reflective method from several starts). The curve model predicts whole
curves; to report (a, b, t0) and t_heal by the *same* definition, the predicted curves are fitted
the same way. SciPy fits one curve per call (milliseconds each, and importing it costs a
command-line query more than the rest of the answer), so this module fits a batch of curves in
one vectorised Levenberg–Marquardt iteration:

- the same starting points as the dataset's fit (curve maximum, half-rise day, steepest slope;
  plateau ×1, ×1.25; rise time ×1, ×3, ×1/3; and a saturated start), each run to convergence and
  the lowest cost kept per curve;
- Marquardt's scaling (damping λ·diag(JᵀJ)), λ divided by 3 after an accepted step and
  multiplied by 4 after a rejected one; steps projected onto the bounds;
- a curve stops when a step changes its cost by less than ``rtol`` relatively, or after
  ``max_iterations``; finished curves leave the active set, so the cost follows the slow ones.

Agreement with the SciPy fit is tested on FE curves (cost, parameters and t_heal).
"""

from __future__ import annotations

import math

import numpy as np

from ratheal.fe_core.curves import SIGMOID_BOUNDS, logistic, sigmoid, sigmoid_jacobian

__all__ = ["fit_sigmoid_batch", "start_points", "parameter_gain"]


def start_points(days: np.ndarray, curves: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """The dataset fit's starting points for each curve, shape (S, m, 3) with S = 7."""
    m = curves.shape[0]
    span = float(days[-1] - days[0]) or 1.0
    a_max = curves.max(axis=1)
    half = 0.5 * a_max
    above = curves >= half[:, None]
    i = np.argmax(above, axis=1)
    has = above.any(axis=1)
    rows = np.arange(m)
    i_prev = np.maximum(i - 1, 0)
    k0, k1 = curves[rows, i_prev], curves[rows, i]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(k1 != k0, (half - k0) / (k1 - k0), 0.0)
    t_cross = days[i_prev] + frac * (days[i] - days[i_prev])
    t_half = np.where(has & (a_max > 0) & (i > 0), t_cross,
                      np.where(has, days[0], days[0] + 0.5 * span))
    slope = np.gradient(curves, days, axis=1).max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        b_slope = np.where((slope > 0) & (a_max > 0), a_max / (4.0 * slope), span / 10.0)
    starts = [np.column_stack([fa * a_max, fb * b_slope, t_half])
              for fa in (1.0, 1.25) for fb in (1.0, 3.0, 1.0 / 3.0)]
    starts.append(np.column_stack([curves.mean(axis=1), np.ones(m),
                                   np.full(m, days[0] - 0.25 * span)]))
    low, high = bounds[:, 0], bounds[:, 1]
    eps = 1e-9 * (high - low)
    return np.clip(np.stack(starts), low + eps, high - eps)


def _jacobian(days, p):
    """Sigmoid values (m, T) and Jacobian (m, T, 3) with respect to (a, b, t0)."""
    kc, da, db, dt0 = sigmoid_jacobian(days, p[:, 0], p[:, 1], p[:, 2])
    return kc, np.stack([da, db, dt0], axis=-1)


def _cost(days, y, p):
    r = sigmoid(days, p[:, 0], p[:, 1], p[:, 2]) - y
    return 0.5 * np.einsum("ij,ij->i", r, r)


def _solve3(mat: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve m 3×3 systems: LAPACK for a few, the adjugate (vectorised) for many."""
    if mat.shape[0] <= 32:
        try:
            return np.linalg.solve(mat, rhs[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            pass
    a, b, c = mat[:, 0, 0], mat[:, 0, 1], mat[:, 0, 2]
    d, e, f = mat[:, 1, 0], mat[:, 1, 1], mat[:, 1, 2]
    g, h, i = mat[:, 2, 0], mat[:, 2, 1], mat[:, 2, 2]
    co = np.stack([e * i - f * h, c * h - b * i, b * f - c * e,
                   f * g - d * i, a * i - c * g, c * d - a * f,
                   d * h - e * g, b * g - a * h, a * e - b * d], axis=1).reshape(-1, 3, 3)
    det = a * co[:, 0, 0] + b * co[:, 1, 0] + c * co[:, 2, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.einsum("mij,mj->mi", co, rhs) / det[:, None]
    return np.where(np.isfinite(x), x, 0.0)


def _normal_equations(p, s, u, y):
    """JᵀJ (m, 3, 3) and Jᵀr (m, 3) at ``p`` from its logistic ``s`` and scaled days ``u``
    (the values of :func:`_jacobian` and :func:`_cost`, without a second logistic)."""
    a, b = p[:, 0, None], p[:, 1, None]
    slope = a * s * (1.0 - s) / b  # dKc/dt, as curves.sigmoid_jacobian
    jac = np.stack([s, -slope * u, -slope], axis=-1)
    jac_t = jac.transpose(0, 2, 1)
    return jac_t @ jac, (jac_t @ (a * s - y)[:, :, None])[:, :, 0]


def _scaled_days(days, p):
    """(t − t0)/b and its logistic for each curve, shape (m, T) each."""
    u = (days - p[:, 2, None]) / p[:, 1, None]
    return u, logistic(u)


def _levenberg_marquardt(days, y, p, low, high, max_iterations, rtol, xtol=1e-9):
    """Damped Gauss–Newton of many curves at once (see the module docstring).

    The logistic of each curve's current point, and its normal equations, are kept from the
    step that reached it: a rejected step leaves them as they are, so one logistic per active
    curve and iteration is computed (the trial's)."""
    p = p.copy()
    u, s = _scaled_days(days, p)
    r = p[:, 0, None] * s - y
    cost = 0.5 * np.einsum("ij,ij->i", r, r)
    jtj, grad = _normal_equations(p, s, u, y)
    lam = np.full(p.shape[0], 1e-3)
    active = np.arange(p.shape[0])
    eye = np.eye(3)
    everyone = True  # while all curves are active, skip the fancy indexing
    for _ in range(max_iterations):
        if active.size == 0:
            break
        if everyone:
            pa, ya, jtj_a, grad_a, lam_a, old = p, y, jtj, grad, lam, cost.copy()
        else:
            pa, ya, jtj_a, grad_a = p[active], y[active], jtj[active], grad[active]
            lam_a, old = lam[active], cost[active]
        lhs = jtj_a + (lam_a[:, None] * (np.einsum("mii->mi", jtj_a) + 1e-12))[:, :, None] * eye
        trial = np.clip(pa - _solve3(lhs, grad_a), low, high)
        tiny = np.all(np.abs(trial - pa) <= xtol * (np.abs(pa) + xtol), axis=1)
        tu, ts = _scaled_days(days, trial)
        tr = trial[:, 0, None] * ts - ya
        new_cost = 0.5 * np.einsum("ij,ij->i", tr, tr)
        better = new_cost < old
        idx = active[better]
        p[idx] = trial[better]
        cost[idx] = new_cost[better]
        lam_a = np.where(better, lam_a / 3.0, lam_a * 4.0)
        lam[active] = lam_a
        change = old - np.where(better, new_cost, old)
        done = (better & (change <= rtol * np.maximum(old, 1e-30))) | tiny | (lam_a > 1e12)
        moved = better & ~done  # curves that go on from a new point need its normal equations
        if moved.any():
            jtj[active[moved]], grad[active[moved]] = _normal_equations(
                trial[moved], ts[moved], tu[moved], ya[moved])
        if done.any():
            active = active[~done]
            everyone = False
    return p, cost


def _solve3_damped(jtj: list[list[float]], lam: float, rhs: list[float]) -> list[float]:
    """Solve (JᵀJ + λ·(diag JᵀJ + 1e-12)·I) x = rhs for one 3×3 system by the adjugate, in
    Python floats (a LAPACK call costs more than the arithmetic at this size); zeros if the
    matrix is singular."""
    (a, b, c), (d, e, f), (g, h, i) = jtj
    a += lam * (a + 1e-12)
    e += lam * (e + 1e-12)
    i += lam * (i + 1e-12)
    co00, co01, co02 = e * i - f * h, c * h - b * i, b * f - c * e
    co10, co11, co12 = f * g - d * i, a * i - c * g, c * d - a * f
    co20, co21, co22 = d * h - e * g, b * g - a * h, a * e - b * d
    det = a * co00 + b * co10 + c * co20
    if det == 0.0 or not math.isfinite(det):
        return [0.0, 0.0, 0.0]
    x, y, z = rhs
    return [(co00 * x + co01 * y + co02 * z) / det, (co10 * x + co11 * y + co12 * z) / det,
            (co20 * x + co21 * y + co22 * z) / det]


def _levenberg_marquardt_one(days, y, p, low, high, max_iterations, rtol, xtol=1e-9):
    """:func:`_levenberg_marquardt` for one curve (the same steps and stopping rules, so the
    same result to round-off), written for the single query's speed: the logistic of the
    current point is kept for its Jacobian, and the 3×3 step is solved in Python floats."""
    a, b, t0 = (float(v) for v in p)
    low_a, low_b, low_t0 = (float(v) for v in low)
    high_a, high_b, high_t0 = (float(v) for v in high)
    u = (days - t0) / b
    s = logistic(u)
    r = a * s - y
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    jac = np.empty((3, days.shape[0]))
    for _ in range(max_iterations):
        slope = a * s * (1.0 - s) / b  # dKc/dt, as curves.sigmoid_jacobian
        jac[0] = s
        np.multiply(slope, u, out=jac[1])
        jac[1] *= -1.0
        np.negative(slope, out=jac[2])
        step = _solve3_damped((jac @ jac.T).tolist(), lam, (jac @ r).tolist())
        ta = min(max(a - step[0], low_a), high_a)
        tb = min(max(b - step[1], low_b), high_b)
        tt0 = min(max(t0 - step[2], low_t0), high_t0)
        tiny = (abs(ta - a) <= xtol * (abs(a) + xtol) and abs(tb - b) <= xtol * (abs(b) + xtol)
                and abs(tt0 - t0) <= xtol * (abs(t0) + xtol))
        tu = (days - tt0) / tb
        ts = logistic(tu)
        tr = ta * ts - y
        new_cost = 0.5 * float(tr @ tr)
        better = new_cost < cost
        change = cost - new_cost if better else 0.0
        old = cost
        if better:
            a, b, t0, cost, u, s, r = ta, tb, tt0, new_cost, tu, ts, tr
            lam /= 3.0
        else:
            lam *= 4.0
        if (better and change <= rtol * max(old, 1e-30)) or tiny or lam > 1e12:
            break
    return np.array([[a, b, t0]]), np.array([cost])


def fit_sigmoid_batch(
    days: np.ndarray,
    curves: np.ndarray,
    *,
    starts: np.ndarray | None = None,
    bounds=SIGMOID_BOUNDS,
    max_iterations: int = 100,
    rtol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares sigmoid of each curve within ``bounds`` (vectorised).

    Parameters
    ----------
    days : ndarray, shape (T,)
    curves : ndarray, shape (m, T)
        Kc(t) in % of intact.
    starts : ndarray, shape (m, 3), optional
        One starting point per curve (e.g. the fit of the nearest training curve). Default: the
        dataset fit's seven starting points (:func:`start_points`), lowest cost kept.
    bounds : three (low, high) pairs
        Bounds of a (%), b (days), t0 (days); default those of the dataset's fit.

    Returns
    -------
    params : ndarray, shape (m, 3)
        a, b, t0.
    cost : ndarray, shape (m,)
        ½ Σ residual² at the fit.
    """
    days = np.asarray(days, dtype=float)
    curves = np.atleast_2d(np.asarray(curves, dtype=float))
    box = np.asarray(bounds, dtype=float)
    low, high = box[:, 0], box[:, 1]
    if starts is not None:
        start = np.clip(np.asarray(starts, dtype=float).reshape(-1, 3), low, high)
        if start.shape[0] == 1:
            return _levenberg_marquardt_one(days, curves[0], start[0], low, high,
                                            max_iterations, rtol)
        return _levenberg_marquardt(days, curves, start, low, high, max_iterations, rtol)
    points = start_points(days, curves, box)
    n_starts, m = points.shape[:2]
    flat_p, flat_c = _levenberg_marquardt(days, np.tile(curves, (n_starts, 1)),
                                          points.reshape(-1, 3), low, high, max_iterations, rtol)
    cost = flat_c.reshape(n_starts, m)
    best = np.argmin(cost, axis=0)
    params = flat_p.reshape(n_starts, m, 3)[best, np.arange(m)]
    return params, cost[best, np.arange(m)]


def parameter_gain(days: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Linear map from a curve perturbation to the fitted (a, b, t0), shape (m, 3, T).

    G = (JᵀJ)⁻¹Jᵀ at the fit (Gauss–Newton): a small change δKc(t) of the fitted curve moves
    the parameters by G·δKc, so a curve covariance Σ gives the parameter covariance G Σ Gᵀ.
    """
    _, jac = _jacobian(days, params)
    jac_t = jac.transpose(0, 2, 1)
    jtj = jac_t @ jac
    jtj += 1e-12 * np.einsum("mii->mi", jtj)[:, :, None] * np.eye(3) + 1e-300 * np.eye(3)
    return np.linalg.solve(jtj, jac_t)
