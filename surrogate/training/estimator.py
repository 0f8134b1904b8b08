"""The scikit-learn estimator of the surrogate: one Gaussian process per sigmoid parameter.

Training only — this module imports scikit-learn and SciPy; the query path never imports it
(the fitted GPs are exported to :class:`~ratheal.surrogate.query.gp_numpy.NumpyGP`).

Why one GP per output: a, b and t0 vary with the inputs on different scales (the plateau a with
the fixation stiffness, the delay t0 with the gap and IFM), so each gets its own anisotropic
length scales, signal variance and noise level. Their posteriors are treated as independent; the
band calibration absorbs the correlation that this neglects.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern, WhiteKernel
from sklearn.utils.validation import check_array, check_is_fitted, check_X_y

from ratheal.surrogate.query.gp_numpy import NumpyGP
from ratheal.surrogate.query.transforms import (
    DEFAULT_FEATURES,
    DEFAULT_OUTPUT_TRANSFORMS,
    OUTPUT_NAMES,
    check_features,
    check_output_transforms,
    feature_bounds,
    feature_matrix,
    forward_output,
    inverse_output,
    scale_features,
)

__all__ = ["GPSurrogate", "KERNELS", "export_gpr", "make_kernel", "fit_gp_columns", "loo_gp"]

#: Kernel names → Matérn ν (``inf`` is the RBF kernel).
KERNELS = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5, "rbf": math.inf}


@dataclass(eq=False, repr=False, kw_only=True)
class _GPSettingsMixin:
    """The GP settings that :class:`GPSurrogate` and
    :class:`~ratheal.surrogate.training.curve_estimator.CurveGP` share, and the kernel and feature
    scaling made from them.

    The estimators are keyword-only dataclasses over these fields (``eq`` and ``repr`` left to
    scikit-learn): their generated ``__init__`` only stores the parameters, as scikit-learn's
    ``get_params``/``clone`` require, and the shared parameters are declared once.
    """

    kernel: str = "matern52"
    n_restarts_optimizer: int = 5
    random_state: int = 0
    input_features: tuple[str, ...] = DEFAULT_FEATURES
    length_scale_bounds: tuple[float, float] = (1e-2, 1e2)
    constant_value_bounds: tuple[float, float] = (1e-3, 1e5)
    noise_level_bounds: tuple[float, float] = (1e-6, 1e-1)
    normalize_y: bool = True

    def _make_kernel(self, n_features: int):
        return make_kernel(self.kernel, n_features, length_scale_bounds=self.length_scale_bounds,
                           constant_value_bounds=self.constant_value_bounds,
                           noise_level_bounds=self.noise_level_bounds)

    def _features(self, X: np.ndarray) -> np.ndarray:
        return scale_features(feature_matrix(X, self.input_features_), self.feature_bounds_)


@dataclass(eq=False, repr=False, kw_only=True)
class GPSurrogate(_GPSettingsMixin, RegressorMixin, BaseEstimator):
    """Gaussian-process regression of the sigmoid parameters (a, b, t0) on a scenario.

    ``X`` has the columns (bodyweight_g, kax_n_per_mm, gap_mm); ``Y`` has the columns
    (a, b, t0). Inputs become scaled features (:mod:`ratheal.surrogate.query.transforms`), outputs
    are transformed, and each transformed output gets its own ``GaussianProcessRegressor`` with the
    kernel ``ConstantKernel · Matérn/RBF(anisotropic) + WhiteKernel``, ``normalize_y=True`` and
    ``n_restarts_optimizer`` restarts of the marginal-likelihood optimiser.

    Parameters
    ----------
    kernel : {"matern52", "matern32", "matern12", "rbf"}
        Stationary part of the covariance.
    n_restarts_optimizer : int
        Restarts of L-BFGS-B from random hyper-parameters (log-uniform within the bounds).
    random_state : int
        Seed of those restarts.
    input_features : tuple of str
        Feature names (see :data:`~ratheal.surrogate.query.transforms.FEATURES`).
    output_transforms : tuple of str
        Transforms of (a, b, t0): ``"identity"`` or ``"log"``.
    length_scale_bounds, constant_value_bounds, noise_level_bounds : tuple of float
        Hyper-parameter bounds (features are in [0, 1]; targets normalised to unit variance).
    normalize_y : bool
        Passed to every ``GaussianProcessRegressor``.

    Attributes
    ----------
    gps_ : list of GaussianProcessRegressor
        One fitted GP per output.
    feature_bounds_ : ndarray, shape (3, 2)
        Scaling of the features (the validity box).
    n_features_in_ : int
        Always 3.
    fit_warnings_ : list of str
        The optimiser's convergence warnings (e.g. a hyper-parameter at a bound), per output.
    """

    output_transforms: tuple[str, ...] = DEFAULT_OUTPUT_TRANSFORMS

    @classmethod
    def from_settings(cls, settings: dict[str, Any] | None, **changes: Any) -> GPSurrogate:
        """An unfitted estimator with the GP settings a model recorded (its metadata's
        ``settings``; JSON lists become tuples, keys that are not estimator parameters are
        ignored), then ``changes``; None gives the defaults."""
        allowed = cls().get_params()
        params = {key: tuple(value) if isinstance(value, list) else value
                  for key, value in (settings or {}).items() if key in allowed}
        return cls(**(params | changes))

    # -- helpers -------------------------------------------------------------------------------

    @staticmethod
    def _check_inputs(X: np.ndarray) -> None:
        if X.shape[1] != 3:
            raise ValueError(
                f"X must have 3 columns (bodyweight_g, kax_n_per_mm, gap_mm), got {X.shape[1]}"
            )
        if not np.all(X > 0):
            raise ValueError("all inputs (bodyweight_g, kax_n_per_mm, gap_mm) must be > 0")

    # -- scikit-learn API ----------------------------------------------------------------------

    def fit(self, X: Any, Y: Any) -> GPSurrogate:
        """Fit one GP per output.

        Parameters
        ----------
        X : array-like, shape (n, 3)
            bodyweight_g, kax_n_per_mm, gap_mm.
        Y : array-like, shape (n, 3)
            a (% of intact), b (days), t0 (days).

        Returns
        -------
        self
        """
        X, Y = check_X_y(X, Y, multi_output=True, y_numeric=True, dtype=float)
        self._check_inputs(X)
        if Y.ndim != 2 or Y.shape[1] != len(OUTPUT_NAMES):
            raise ValueError(f"Y must have the columns {OUTPUT_NAMES}")
        self.input_features_ = check_features(self.input_features)
        self.output_transforms_ = check_output_transforms(self.output_transforms)
        for j, t in enumerate(self.output_transforms_):
            if t == "log" and not np.all(Y[:, j] > 0):
                raise ValueError(f"output {OUTPUT_NAMES[j]} must be > 0 for the log transform")
        if X.shape[0] < 5:
            raise ValueError(f"need at least 5 training scenarios, got {X.shape[0]}")
        self.n_features_in_ = X.shape[1]
        self.feature_bounds_ = feature_bounds(self.input_features_)
        F = self._features(X)
        Z = forward_output(Y, self.output_transforms_)
        self.gps_, self.fit_warnings_ = fit_gp_columns(
            F, Z, self._make_kernel, names=OUTPUT_NAMES, normalize_y=self.normalize_y,
            n_restarts_optimizer=self.n_restarts_optimizer, random_state=self.random_state)
        return self

    def predict_transformed(self, X: Any, return_std: bool = True):
        """Posterior mean (and std) of the transformed outputs, each of shape (m, 3)."""
        check_is_fitted(self, "gps_")
        X = check_array(X, dtype=float)
        self._check_inputs(X)
        F = self._features(X)
        results = [gp.predict(F, return_std=return_std) for gp in self.gps_]
        if not return_std:
            return np.column_stack(results)
        return (np.column_stack([r[0] for r in results]),
                np.column_stack([r[1] for r in results]))

    def predict(self, X: Any) -> np.ndarray:
        """Point prediction of (a, b, t0) in natural units (inverse transform of the mean)."""
        return inverse_output(self.predict_transformed(X, return_std=False),
                              self.output_transforms_)

    # -- extras --------------------------------------------------------------------------------

    def loo_transformed(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form leave-one-out predictions of the transformed outputs.

        With the hyper-parameters kept at their fitted values, the LOO predictive mean and
        variance of training point i are (Rasmussen & Williams 2006, Eq. 5.12)
        ``μ₋ᵢ = yᵢ − αᵢ/[K⁻¹]ᵢᵢ`` and ``σ²₋ᵢ = 1/[K⁻¹]ᵢᵢ`` (for a noisy observation, like
        ``predict(return_std=True)``), undone from ``normalize_y``.

        Returns
        -------
        mean, sd : ndarray, shape (n, 3)
        """
        check_is_fitted(self, "gps_")
        results = [loo_gp(gp) for gp in self.gps_]
        return (np.column_stack([r[0] for r in results]),
                np.column_stack([r[1] for r in results]))

    def to_numpy(self) -> list[NumpyGP]:
        """Export the fitted GPs to plain arrays (see :func:`export_gpr`)."""
        check_is_fitted(self, "gps_")
        return [export_gpr(gp) for gp in self.gps_]

    def hyperparameters(self) -> dict[str, dict[str, Any]]:
        """Fitted kernel and log-marginal likelihood per output (JSON-ready)."""
        check_is_fitted(self, "gps_")
        return {
            name: {"kernel": str(gp.kernel_),
                   "log_marginal_likelihood": float(gp.log_marginal_likelihood_value_),
                   "fit_warnings": [w.split(": ", 1)[1] for w in self.fit_warnings_
                                    if w.startswith(f"{name}: ")]}
            for name, gp in zip(OUTPUT_NAMES, self.gps_, strict=True)
        }


def make_kernel(
    name: str,
    n_features: int,
    *,
    length_scale_bounds: tuple[float, float],
    constant_value_bounds: tuple[float, float],
    noise_level_bounds: tuple[float, float],
):
    """``ConstantKernel · Matérn/RBF(anisotropic, ℓ₀ = 0.5) + WhiteKernel(10⁻³)``."""
    if name not in KERNELS:
        raise ValueError(f"kernel must be one of {sorted(KERNELS)}, got {name!r}")
    nu = KERNELS[name]
    scale = np.full(n_features, 0.5)
    if nu == math.inf:
        stationary = RBF(length_scale=scale, length_scale_bounds=length_scale_bounds)
    else:
        stationary = Matern(length_scale=scale, length_scale_bounds=length_scale_bounds, nu=nu)
    return ConstantKernel(1.0, constant_value_bounds) * stationary + WhiteKernel(
        1e-3, noise_level_bounds
    )


def fit_gp_columns(
    F: np.ndarray,
    Z: np.ndarray,
    kernel_factory: Any,
    *,
    names: Any,
    normalize_y: bool,
    n_restarts_optimizer: int,
    random_state: int,
) -> tuple[list[GaussianProcessRegressor], list[str]]:
    """One fitted ``GaussianProcessRegressor`` per column of ``Z``, and the optimiser warnings.

    ``kernel_factory(n_features)`` makes a fresh kernel; warnings are prefixed ``"name: "``.
    """
    gps, fit_warnings = [], []
    for j in range(Z.shape[1]):
        gp = GaussianProcessRegressor(
            kernel=kernel_factory(F.shape[1]),
            normalize_y=normalize_y,
            n_restarts_optimizer=n_restarts_optimizer,
            random_state=random_state,
        )
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            gps.append(gp.fit(F, Z[:, j]))
        for w in caught:
            if issubclass(w.category, ConvergenceWarning):
                fit_warnings.append(f"{names[j]}: {w.message}")
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return gps, fit_warnings


def loo_gp(gp: GaussianProcessRegressor) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form leave-one-out mean and SD of a fitted GP's training targets.

    Rasmussen & Williams (2006), Eq. 5.12, at the fitted hyper-parameters:
    ``μ₋ᵢ = yᵢ − αᵢ/[K⁻¹]ᵢᵢ``, ``σ²₋ᵢ = 1/[K⁻¹]ᵢᵢ`` (noisy observation), undone from
    ``normalize_y``.
    """
    n = gp.L_.shape[0]
    k_inv = cho_solve((gp.L_, True), np.eye(n), check_finite=False)
    diag = np.diag(k_inv)
    y = gp.y_train_
    mean = (y - gp.alpha_ / diag) * gp._y_train_std + gp._y_train_mean
    return mean, np.sqrt(1.0 / diag) * gp._y_train_std


def export_gpr(gp: GaussianProcessRegressor) -> NumpyGP:
    """Plain-array copy of a fitted ``C · Matérn/RBF + White`` GP regressor.

    Raises ``ValueError`` for any other kernel structure.
    """
    kernel = gp.kernel_
    try:
        product, white = kernel.k1, kernel.k2
        const, stationary = product.k1, product.k2
    except AttributeError:
        raise ValueError(f"cannot export kernel {kernel}") from None
    if not (isinstance(const, ConstantKernel) and isinstance(white, WhiteKernel)
            and isinstance(stationary, RBF)):  # Matern subclasses RBF
        raise ValueError(f"cannot export kernel {kernel}")
    nu = float(stationary.nu) if isinstance(stationary, Matern) else math.inf
    n_features = gp.X_train_.shape[1]
    length_scale = np.broadcast_to(
        np.asarray(stationary.length_scale, dtype=float), (n_features,)
    ).copy()
    n = gp.L_.shape[0]
    l_inv = solve_triangular(gp.L_, np.eye(n), lower=True, check_finite=False)
    return NumpyGP(
        x_train=np.array(gp.X_train_, dtype=float),
        alpha=np.array(gp.alpha_, dtype=float).reshape(n),
        l_inv=l_inv,
        length_scale=length_scale,
        constant=float(const.constant_value),
        nu=nu,
        noise=float(white.noise_level),
        y_mean=float(np.squeeze(gp._y_train_mean)),
        y_std=float(np.squeeze(gp._y_train_std)),
    )
