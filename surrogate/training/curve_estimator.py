"""The scikit-learn estimator of the curve model: GPs of the principal components of Kc(t).

Training only (imports scikit-learn and SciPy). The fitted model is exported to a
:class:`~ratheal.surrogate.query.curve_basis.CurveBasis` (numpy arrays) for the query path; see that
module for the model and why it exists beside the GPs of (a, b, t0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_array, check_is_fitted, check_X_y

from ratheal.surrogate.query.curve_basis import DEFAULT_CURVE_COMPONENTS, CurveBasis
from ratheal.surrogate.query.transforms import (
    check_features,
    feature_bounds,
)
from ratheal.surrogate.training.estimator import (
    GPSurrogate,
    _GPSettingsMixin,
    export_gpr,
    fit_gp_columns,
    loo_gp,
)

__all__ = ["CurveGP", "DEFAULT_CURVE_COMPONENTS"]


@dataclass(eq=False, repr=False, kw_only=True)
class CurveGP(_GPSettingsMixin, RegressorMixin, BaseEstimator):
    """GP regression of whole Kc(t) curves through their leading principal components.

    ``X`` has the columns (bodyweight_g, kax_n_per_mm, gap_mm); ``Y`` holds one curve per row,
    all on the same days. The curves are centred on their mean, the ``n_components`` leading
    right singular vectors are kept, and each score gets its own ``GaussianProcessRegressor``
    with the kernel of :class:`~ratheal.surrogate.training.estimator.GPSurrogate` (same parameters).

    Parameters
    ----------
    n_components : int
        Principal components kept (≥ 1, at most min(n, T)).
    kernel, n_restarts_optimizer, random_state, input_features, length_scale_bounds,
    constant_value_bounds, noise_level_bounds, normalize_y
        As for :class:`~ratheal.surrogate.training.estimator.GPSurrogate`.

    Attributes
    ----------
    mean_curve_ : ndarray, shape (T,)
    components_ : ndarray, shape (k, T)
    explained_variance_ratio_ : ndarray, shape (k,)
    truncation_rms_ : float
        RMS over all training points of curve − its k-component reconstruction (% of intact).
    train_scores_ : ndarray, shape (n, k)
    gps_ : list of GaussianProcessRegressor
    fit_warnings_ : list of str
    """

    n_components: int = DEFAULT_CURVE_COMPONENTS

    def fit(self, X: Any, Y: Any) -> CurveGP:
        """Fit the principal components and one GP per score.

        Parameters
        ----------
        X : array-like, shape (n, 3)
        Y : array-like, shape (n, T)
            Kc(t) in % of intact on common days.
        """
        X, Y = check_X_y(X, Y, multi_output=True, y_numeric=True, dtype=float)
        GPSurrogate._check_inputs(X)
        if Y.ndim != 2 or Y.shape[1] < 2:
            raise ValueError("Y must hold one curve (≥ 2 days) per row")
        k = int(self.n_components)
        if not 1 <= k <= min(Y.shape):
            raise ValueError(f"n_components must be between 1 and {min(Y.shape)}, got {k}")
        if X.shape[0] < 5:
            raise ValueError(f"need at least 5 training scenarios, got {X.shape[0]}")
        self.n_features_in_ = X.shape[1]
        self.input_features_ = check_features(self.input_features)
        self.feature_bounds_ = feature_bounds(self.input_features_)
        self.mean_curve_ = Y.mean(axis=0)
        centred = Y - self.mean_curve_
        _, sing, vt = np.linalg.svd(centred, full_matrices=False)
        # Deterministic signs: the largest-magnitude entry of each component is positive.
        signs = np.sign(vt[np.arange(vt.shape[0]), np.argmax(np.abs(vt), axis=1)])
        vt = vt * signs[:, None]
        self.components_ = vt[:k].copy()
        total = float(np.sum(sing * sing))
        self.explained_variance_ratio_ = (sing[:k] ** 2 / total if total > 0
                                          else np.zeros(k))
        scores = centred @ self.components_.T
        self.train_scores_ = scores
        resid = centred - scores @ self.components_
        self.truncation_rms_ = float(np.sqrt(np.mean(resid * resid)))
        self.gps_, self.fit_warnings_ = fit_gp_columns(
            self._features(X), scores, self._make_kernel,
            names=[f"pc{j}" for j in range(k)], normalize_y=self.normalize_y,
            n_restarts_optimizer=self.n_restarts_optimizer, random_state=self.random_state)
        return self

    def predict_scores(self, X: Any) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and SD of the scores, each shape (m, k)."""
        check_is_fitted(self, "gps_")
        X = check_array(X, dtype=float)
        GPSurrogate._check_inputs(X)
        F = self._features(X)
        results = [gp.predict(F, return_std=True) for gp in self.gps_]
        return (np.column_stack([r[0] for r in results]),
                np.column_stack([r[1] for r in results]))

    def predict(self, X: Any) -> np.ndarray:
        """Mean curves, shape (m, T)."""
        mean, _ = self.predict_scores(X)
        return self.mean_curve_ + mean @ self.components_

    def loo_curves(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form leave-one-out mean curves and their (uncalibrated) variance, (n, T) each.

        The scores are left out one at a time
        (:func:`~ratheal.surrogate.training.estimator.loo_gp`); the mean curve and components stay
        those of all training curves (a small optimism, absorbed by calibrating on these predictions
        and checked on the validation design).
        """
        check_is_fitted(self, "gps_")
        results = [loo_gp(gp) for gp in self.gps_]
        mean = np.column_stack([r[0] for r in results])
        sd = np.column_stack([r[1] for r in results])
        comps = self.components_
        return self.mean_curve_ + mean @ comps, (sd * sd) @ (comps * comps)

    def to_basis(
        self, days: np.ndarray, *, inflation: float, floor_sd: float, start_params: np.ndarray
    ) -> CurveBasis:
        """Plain-array export for the query path.

        ``start_params`` (n, 3) are the sigmoid fits of the training curves (starting points
        of the query-time fits).
        """
        check_is_fitted(self, "gps_")
        days = np.asarray(days, dtype=float)
        if days.shape != self.mean_curve_.shape:
            raise ValueError("days do not match the training curves")
        return CurveBasis(days=days.copy(), mean_curve=self.mean_curve_.copy(),
                          components=self.components_.copy(),
                          gps=tuple(export_gpr(gp) for gp in self.gps_),
                          inflation=float(inflation), floor_sd=float(floor_sd),
                          start_scores=self.train_scores_.copy(),
                          start_params=np.asarray(start_params, dtype=float).copy())

    def hyperparameters(self) -> dict[str, dict[str, Any]]:
        """Fitted kernel, log-marginal likelihood and explained variance per component."""
        check_is_fitted(self, "gps_")
        return {
            f"pc{j}": {"kernel": str(gp.kernel_),
                       "log_marginal_likelihood": float(gp.log_marginal_likelihood_value_),
                       "explained_variance_ratio": float(self.explained_variance_ratio_[j]),
                       "fit_warnings": [w.split(": ", 1)[1] for w in self.fit_warnings_
                                        if w.startswith(f"pc{j}: ")]}
            for j, gp in enumerate(self.gps_)
        }
