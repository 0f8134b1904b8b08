"""Fit the union/stall regime classifier and measure it (training side: scikit-learn).

The label, the classifier and what the query path does with it: :mod:`ratheal.surrogate.query.
regime`. Here: the scikit-learn ``GaussianProcessClassifier`` (Laplace approximation) on the
scaled features of the training runs, its latent posterior as a :class:`NumpyGP` (mean and
variance, checked against scikit-learn), the export of its mean (what a query uses), and its
leave-one-out figures (refits with the hyper-parameters held at their fitted values).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from ratheal.surrogate.query.gp_numpy import NumpyGP
from ratheal.surrogate.query.regime import (
    NEIGHBOURS_PER_OUTCOME,
    UNCERTAIN_P,
    UNION_LEVEL_PERCENT,
    LatentMean,
    RegimeClassifier,
    union_labels,
    union_probability,
)

__all__ = ["fit_regime_classifier", "classifier_figures", "CLASSIFIER_KERNEL", "LOG_LOSS_EPS"]

#: Kernel of the classifier's latent GP: C · Matérn 5/2 (anisotropic), the regression GPs'
#: default family (docs/SURROGATE.md §2) [assume: surrogate].
CLASSIFIER_KERNEL = "C(1, (1e-2, 1e4)) · Matern(ℓ = [0.5]×3, (1e-2, 1e2), ν = 5/2)"
#: Probabilities are clipped to [eps, 1 − eps] for the log-loss.
LOG_LOSS_EPS = 1e-12
#: Optimizer restarts of the classifier's hyper-parameters (log-uniform random starts).
N_RESTARTS = 1


def _sklearn_classifier(optimizer: Any = "fmin_l_bfgs_b", kernel: Any = None) -> Any:
    from sklearn.gaussian_process import GaussianProcessClassifier
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern

    if kernel is None:
        kernel = ConstantKernel(1.0, (1e-2, 1e4)) * Matern(
            length_scale=[0.5] * 3, length_scale_bounds=(1e-2, 1e2), nu=2.5)
    return GaussianProcessClassifier(kernel=kernel, optimizer=optimizer,
                                     n_restarts_optimizer=N_RESTARTS if optimizer else 0,
                                     random_state=0)


def _latent_gp(gpc: Any) -> NumpyGP:
    """The fitted binary Laplace classifier's latent posterior as a :class:`NumpyGP`."""
    base = gpc.base_estimator_
    kernel = base.kernel_
    constant = float(kernel.k1.constant_value)
    matern = kernel.k2
    l_inv = np.linalg.inv(base.L_) * base.W_sr_[None, :]
    return NumpyGP(x_train=np.asarray(base.X_train_, dtype=float),
                   alpha=np.asarray(base.y_train_ - base.pi_, dtype=float),
                   l_inv=l_inv, length_scale=np.atleast_1d(matern.length_scale).astype(float),
                   constant=constant, nu=float(matern.nu), noise=0.0, y_mean=0.0, y_std=1.0)


def classifier_figures(union: np.ndarray, p_union: np.ndarray,
                       uncertain_p: tuple[float, float] = UNCERTAIN_P) -> dict[str, Any]:
    """Accuracy (p_union > 0.5 against the label), mean log-loss and the number near the
    boundary of predicted probabilities ``p_union`` for runs of labels ``union``."""
    p = np.clip(np.asarray(p_union, dtype=float), LOG_LOSS_EPS, 1.0 - LOG_LOSS_EPS)
    y = np.asarray(union, dtype=bool)
    loss = -np.where(y, np.log(p), np.log1p(-p))
    near = (p > uncertain_p[0]) & (p < uncertain_p[1])
    return {"n": int(y.size), "n_union": int(y.sum()),
            "accuracy": float(np.mean((p > 0.5) == y)), "log_loss": float(np.mean(loss)),
            "n_near_boundary": int(near.sum()),
            "accuracy_away_from_boundary": float(np.mean((p > 0.5)[~near] == y[~near]))
            if (~near).any() else None}


def _loo_probabilities(gpc: Any, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Leave-one-out p_union: a refit without each run, hyper-parameters fixed at the fit."""
    p = np.empty(y.size)
    kernel = gpc.kernel_
    for i in range(y.size):
        keep = np.arange(y.size) != i
        if y[keep].all() or not y[keep].any():
            p[i] = float(y[keep][0])
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            refit = _sklearn_classifier(optimizer=None, kernel=kernel).fit(x[keep], y[keep])
        latent = _latent_gp(refit)
        p[i] = float(union_probability(latent.predict(x[i : i + 1]))[0])
    return p


def fit_regime_classifier(x: np.ndarray, days: np.ndarray, kc: np.ndarray,
                          params: np.ndarray, *, loo: bool = True
                          ) -> tuple[RegimeClassifier | None, dict[str, Any]]:
    """Fit the classifier on the training runs; None (and why) when all have one outcome.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        Scaled features of the training runs (the regression GPs' inputs).
    days : ndarray, shape (T,)
        Their common simulated days.
    kc : ndarray, shape (n, T)
        Their FE curves, % of intact.
    params : ndarray, shape (n, 3)
        Their sigmoid fits (a, b, t0).
    loo : bool
        Also compute the leave-one-out figures (n refits with fixed hyper-parameters).

    Returns
    -------
    classifier : RegimeClassifier or None
    meta : dict
        Label definition, counts, kernel, settings and (with ``loo``) the LOO figures.
    """
    union = union_labels(list(kc))
    meta: dict[str, Any] = {
        "label": f"union when the FE curve reaches {UNION_LEVEL_PERCENT:g} % of intact by its "
                 "last simulated day, else stall",
        "n_train": int(union.size), "n_union": int(union.sum()),
    }
    if union.all() or not union.any():
        meta["skipped"] = ("all training runs have one outcome: no union/stall boundary in the "
                           "data, no classifier")
        return None, meta
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gpc = _sklearn_classifier().fit(x, union.astype(int))
    classifier = RegimeClassifier(latent=LatentMean.from_gp(_latent_gp(gpc)), union=union,
                                  days=np.asarray(days, float), curves=np.asarray(kc, float),
                                  params=np.asarray(params, float))
    meta.update({
        "method": "Gaussian-process classifier, Laplace approximation (scikit-learn "
                  "GaussianProcessClassifier); p_union = σ(latent posterior mean)",
        "kernel": str(gpc.kernel_), "kernel_prior": CLASSIFIER_KERNEL,
        "log_marginal_likelihood": float(gpc.log_marginal_likelihood_value_),
        "uncertain_p": list(UNCERTAIN_P), "neighbours_per_outcome": NEIGHBOURS_PER_OUTCOME,
        "train_fit": classifier_figures(union, classifier.p_union(x)),
        "fit_warnings": sorted({str(w.message) for w in caught}),
    })
    if loo:
        p_loo = _loo_probabilities(gpc, x, union.astype(int))
        meta["loo"] = {**classifier_figures(union, p_loo),
                       "method": "refit without each run, hyper-parameters fixed at the fit"}
    if not math.isfinite(meta["log_marginal_likelihood"]):
        raise ValueError("the regime classifier's fit did not converge")
    return classifier, meta
