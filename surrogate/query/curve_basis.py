"""The curve model: Kc(t) on the simulated days from GPs of its principal components (numpy only).

Why a second model beside the GPs of (a, b, t0)
-----------------------------------------------
The sigmoid summarises an FE curve in three numbers, but our curves are not sigmoids to within a
few per cent (the per-run max misfit of the training data is 5–12 % of intact, see
docs/DATA.md), and a, b, t0 are poorly determined for curves that stall or rise late, which makes
them rough functions of the inputs. The *curve* is a smoother function of the inputs than its
parameters. So the predicted Kc(t) and its band come from a GP model of the curve itself:

    Kc(x, t) ≈ μ(t) + Σ_j z_j(x) · V_j(t),   j = 1..k

where μ is the mean training curve, V_j the leading right singular vectors of the centred training
curves (principal components, orthonormal over the simulated days) and z_j(x) independent GPs of
the scores (the same kernel family as the parameter GPs). With independent posteriors
N(m_j, s_j²) the curve variance is Σ_j s_j² V_j(t)², and the band is

    sd(t) = sqrt(c² · Σ_j s_j² V_j(t)² + r²),   band = mean ± z · sd   (lower clipped at 0)

with r the RMS truncation error of the training curves (what k components leave out) and c
calibrated on closed-form leave-one-out predictions, as for the sigmoid band
(:mod:`ratheal.surrogate.query.band`). The paper's parameters (a, b, t0), their SDs and t_heal are
then those of the sigmoid fitted to the predicted curve (:mod:`.sigmoid_batch`), the definition
of the training data; the GPs of (a, b, t0) answer only when the curve model is not kept.

Days between simulated days are interpolated linearly (the simulated days are daily); days after
the simulated horizon are not covered by this model (the caller extrapolates with the sigmoid).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ratheal.surrogate.query.gp_numpy import NumpyGP, StackedGPs

__all__ = ["CurveBasis", "DEFAULT_CURVE_COMPONENTS"]

#: Principal components of the curve model [assume: surrogate]. Five hold > 99.9 % of the
#: variance of the FE training curves; by leave-one-out 3 / 5 / 8 components give a median max
#: curve error of 6.93 / 6.32 / 6.20 % of intact on a 168-run training set (docs/SURROGATE.md §4b).
DEFAULT_CURVE_COMPONENTS = 5


#: Up to this many scenarios the score GPs are evaluated together (:class:`StackedGPs`: fewer
#: numpy calls, what a single query needs); for more, one GP at a time (large per-GP matrix
#: products, measured faster for 10,000 scenarios). Both give the same result to round-off.
STACKED_MAX_SCENARIOS = 16


@dataclass(frozen=True, eq=False)
class CurveBasis:
    """Principal-component GP model of Kc(t) on the simulated days.

    Attributes
    ----------
    days : ndarray, shape (T,)
        Simulated days the basis is defined on (increasing).
    mean_curve : ndarray, shape (T,)
        Mean training curve μ(t), % of intact.
    components : ndarray, shape (k, T)
        Principal components V_j(t) (orthonormal rows).
    gps : tuple of NumpyGP
        One GP per component score.
    inflation : float
        Calibrated factor ``c`` on the GP part of the SD.
    floor_sd : float
        RMS truncation error ``r`` of the training curves, % of intact.
    start_scores : ndarray, shape (n, k)
        Scores of the training curves.
    start_params : ndarray, shape (n, 3)
        Sigmoid fits (a, b, t0) of the training curves: the fit of a predicted curve starts
        from that of the training curve nearest to it (:meth:`sigmoid_starts`).
    """

    days: np.ndarray
    mean_curve: np.ndarray
    components: np.ndarray
    gps: tuple[NumpyGP, ...]
    inflation: float
    floor_sd: float
    start_scores: np.ndarray
    start_params: np.ndarray

    @property
    def n_components(self) -> int:
        """Number of principal components k."""
        return int(self.components.shape[0])

    @functools.cached_property
    def _stacked(self) -> StackedGPs | None:
        """The score GPs evaluated together, when they share training inputs and ν."""
        try:
            return StackedGPs(self.gps)
        except ValueError:
            return None

    def scores(self, x_scaled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GP posterior mean and SD of the scores at scaled features, each shape (m, k)."""
        if self._stacked is not None and x_scaled.shape[0] <= STACKED_MAX_SCENARIOS:
            return self._stacked.predict(x_scaled)
        mean = np.empty((x_scaled.shape[0], self.n_components))
        sd = np.empty_like(mean)
        for j, gp in enumerate(self.gps):
            mean[:, j], sd[:, j] = gp.predict(x_scaled, return_std=True)
        return mean, sd

    def sigmoid_starts(self, score_mean: np.ndarray) -> np.ndarray:
        """(a, b, t0) of the nearest training curve (in score space) for each prediction."""
        d2 = (np.einsum("mk,mk->m", score_mean, score_mean)[:, None]
              - 2.0 * score_mean @ self.start_scores.T
              + np.einsum("nk,nk->n", self.start_scores, self.start_scores)[None, :])
        return self.start_params[np.argmin(d2, axis=1)]

    def parameter_sd(self, gain: np.ndarray, score_sd: np.ndarray) -> np.ndarray:
        """SDs of the fitted (a, b, t0) from the calibrated curve covariance, shape (m, 3).

        With the gain G (m, 3, T) of the fit (:func:`~.sigmoid_batch.parameter_gain`) and the
        curve covariance c² Σ_j s_j² V_j V_jᵀ + r² I, the parameter covariance is
        c² Σ_j s_j² (G V_j)(G V_j)ᵀ + r² G Gᵀ; its diagonal is returned.
        """
        gv = gain @ self.components.T  # (m, 3, k)
        var = (self.inflation ** 2 * np.einsum("mik,mk->mi", gv * gv, score_sd * score_sd)
               + self.floor_sd ** 2 * np.einsum("mit,mit->mi", gain, gain))
        return np.sqrt(var)

    def basis_at(self, days: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """μ(t) and V(t) at ``days`` (linear interpolation; days must lie within the basis)."""
        days = np.asarray(days, dtype=float)
        if days.size and (days.min() < self.days[0] or days.max() > self.days[-1]):
            raise ValueError(f"days must lie within {self.days[0]:g}..{self.days[-1]:g}")
        if days.shape == self.days.shape and np.array_equal(days, self.days):
            return self.mean_curve, self.components
        mean = np.interp(days, self.days, self.mean_curve)
        comps = np.stack([np.interp(days, self.days, v) for v in self.components])
        return mean, comps

    def curve(
        self, score_mean: np.ndarray, score_sd: np.ndarray, days: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mean curve and uncalibrated GP variance at ``days``, each shape (m, T)."""
        mu, comps = self.basis_at(days)
        return mu + score_mean @ comps, (score_sd * score_sd) @ (comps * comps)

    def band(
        self, score_mean: np.ndarray, score_sd: np.ndarray, days: np.ndarray, z: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean (clipped at 0), lower, upper and SD of the calibrated band, each (m, T)."""
        kc, var = self.curve(score_mean, score_sd, days)
        kc = np.maximum(kc, 0.0)  # a stiffness is not negative (the PCs can dip below 0)
        sd = np.sqrt(self.inflation * self.inflation * var + self.floor_sd * self.floor_sd)
        return kc, np.maximum(kc - z * sd, 0.0), kc + z * sd, sd

    def to_arrays(self, prefix: str = "curve__") -> dict[str, np.ndarray]:
        """Arrays for the ``.npz`` side of the artifact."""
        arrays = {f"{prefix}days": np.asarray(self.days, dtype=float),
                  f"{prefix}mean": np.asarray(self.mean_curve, dtype=float),
                  f"{prefix}components": np.asarray(self.components, dtype=float),
                  f"{prefix}start_scores": np.asarray(self.start_scores, dtype=float),
                  f"{prefix}start_params": np.asarray(self.start_params, dtype=float)}
        for j, gp in enumerate(self.gps):
            arrays.update(gp.to_arrays(f"{prefix}pc{j}__"))
        return arrays

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], *, inflation: float, floor_sd: float,
        prefix: str = "curve__",
    ) -> CurveBasis:
        """Inverse of :meth:`to_arrays`; raises ``KeyError``/``ValueError`` on bad arrays."""
        days = np.asarray(arrays[f"{prefix}days"], dtype=float)
        mean = np.asarray(arrays[f"{prefix}mean"], dtype=float)
        comps = np.asarray(arrays[f"{prefix}components"], dtype=float)
        if comps.ndim != 2 or comps.shape[1] != days.size or mean.shape != days.shape:
            raise ValueError("curve basis arrays have inconsistent shapes")
        if days.size < 2 or np.any(np.diff(days) <= 0):
            raise ValueError("curve basis days must increase")
        gps = tuple(NumpyGP.from_arrays(arrays, f"{prefix}pc{j}__")
                    for j in range(comps.shape[0]))
        scores = np.asarray(arrays[f"{prefix}start_scores"], dtype=float)
        params = np.asarray(arrays[f"{prefix}start_params"], dtype=float)
        if (scores.ndim != 2 or scores.shape[1] != comps.shape[0]
                or params.shape != (scores.shape[0], 3)):
            raise ValueError("curve basis start arrays have inconsistent shapes")
        return cls(days=days, mean_curve=mean, components=comps, gps=gps,
                   inflation=float(inflation), floor_sd=float(floor_sd),
                   start_scores=scores, start_params=params)
