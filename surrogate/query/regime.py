"""The union/stall regime of a scenario and the band near the boundary (numpy only).

Where the FE response switches between healing and stalling over the inputs, a smooth regression
of the curve averages the two outcomes and its band covers neither well. The regime classifier
says how likely each outcome is, and near the boundary the answer says so and its band is widened
to cover both outcomes.

Label and classifier
--------------------
A training run is *union* when its simulated Kc reaches :data:`UNION_LEVEL_PERCENT` (90 % of
intact, the healing level of the training data) on or before its last simulated day, else
*stall* (:func:`union_labels`; a property of the FE run itself, not of its sigmoid fit). The
classifier is a Gaussian-process classifier (Laplace approximation, scikit-learn's
``GaussianProcessClassifier``, fitted on the training side) over the same scaled features as the
regression GPs, exported as a :class:`~.gp_numpy.NumpyGP` of the latent function f:

    mean f* = k*ᵀ (y − π),   var f* = C − ‖L⁻¹ W^½ k*‖²,   L = chol(I + W^½ K W^½)

(R&W 2006 Alg. 3.2; y ∈ {0, 1} the labels, π = σ(f̂) at the mode, W = π(1 − π)), so the stored
``alpha`` is y − π and ``l_inv`` is L⁻¹ W^½. The probability of union is the logistic of the
latent posterior mean (the plug-in, or MAP, probability; its sign is scikit-learn's
``predict``),

    p_union = σ(mean f*).

Not the logistic averaged over the latent posterior (scikit-learn's ``predict_proba``, or
MacKay's σ(mean/sqrt(1 + π var/8))): on (nearly) separable labels, the case of a sharp boundary,
the Laplace fit drives the signal variance C up and the latent variance stays of that order
even at the training runs, so the averaged probability stays between about 0.3 and 0.7 deep
inside either regime (measured on the two-regime test data: 0.65 at a scenario whose
neighbours all heal) and cannot tell the boundary from the rest. The plug-in is sharp where the
data are and tends to 0.5 (flagged) far from them, where the latent mean returns to its prior 0.

Near the boundary
-----------------
A scenario is *near the boundary* when :data:`UNCERTAIN_P` [0] < p_union < :data:`UNCERTAIN_P`
[1] (both outcomes have at least a 5 % chance). Its band is then the union of the predicted band
and the envelope of the FE curves of the :data:`NEIGHBOURS_PER_OUTCOME` nearest training runs of
each outcome (distance in the scaled features divided by the classifier's length scales), and its
t_heal interval is that of the widened band: its early bound the earlier of the two, its late
bound open (NaN) since a stalled neighbour never reaches 90 %. On days after the simulated ones
the neighbours' curves are their sigmoid fits. Away from the boundary nothing changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ratheal.fe_core.curves import HEALED_LEVEL_PERCENT, first_crossing, logistic, sigmoid
from ratheal.surrogate.query.gp_numpy import NumpyGP

__all__ = ["RegimeClassifier", "UNCERTAIN_P", "NEIGHBOURS_PER_OUTCOME", "UNION_LEVEL_PERCENT",
           "REGIME_PREFIX", "union_labels", "union_probability"]

#: A run is "union" when its FE curve reaches this level (% of intact) by its last simulated day.
UNION_LEVEL_PERCENT = HEALED_LEVEL_PERCENT
#: p_union strictly between these is "near the union/stall boundary" [assume: surrogate]: each
#: outcome has at least a 5 % chance.
UNCERTAIN_P = (0.05, 0.95)
#: Training runs of each outcome whose FE curves widen the band near the boundary
#: [assume: surrogate].
NEIGHBOURS_PER_OUTCOME = 3
#: Prefix of the classifier's arrays in the model's ``.npz``.
REGIME_PREFIX = "regime__"


def union_labels(kc: list[np.ndarray] | np.ndarray,
                 level: float = UNION_LEVEL_PERCENT) -> np.ndarray:
    """Per FE run, True when its Kc reaches ``level`` on or before its last simulated day.

    Parameters
    ----------
    kc : sequence of ndarray
        The FE curves (Kc in % of intact on the simulated days), one per run.
    level : float
        The healing level, % of intact.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    return np.array([bool(np.any(np.asarray(k, dtype=float) >= level)) for k in kc], dtype=bool)


def union_probability(latent_mean: np.ndarray) -> np.ndarray:
    """σ(mean): the plug-in probability of union from the latent posterior mean."""
    return logistic(latent_mean)


@dataclass(frozen=True, eq=False)
class RegimeClassifier:
    """The exported union/stall classifier and the training curves that widen the band.

    Attributes
    ----------
    latent : NumpyGP
        Latent GP of the Laplace classifier (``alpha`` = y − π, ``l_inv`` = L⁻¹ W^½, no noise,
        no normalisation); its ``x_train`` are the training runs' scaled features.
    union : ndarray of bool, shape (n,)
        The training runs' labels.
    days : ndarray, shape (T,)
        Simulated days of ``curves`` (increasing).
    curves : ndarray, shape (n, T)
        The training runs' FE curves, % of intact.
    params : ndarray, shape (n, 3)
        Their sigmoid fits (a, b, t0): the curves after the simulated days.
    uncertain_p : tuple of float
        Open interval of p_union that is "near the boundary".
    neighbours : int
        Training runs of each outcome whose curves widen the band.
    """

    latent: NumpyGP
    union: np.ndarray
    days: np.ndarray
    curves: np.ndarray
    params: np.ndarray
    uncertain_p: tuple[float, float] = UNCERTAIN_P
    neighbours: int = NEIGHBOURS_PER_OUTCOME

    def __post_init__(self) -> None:
        n = self.latent.n_train
        if (self.union.shape != (n,) or self.curves.shape != (n, self.days.size)
                or self.params.shape != (n, 3)):
            raise ValueError("regime classifier arrays do not match its training inputs")
        if self.union.all() or not self.union.any():
            raise ValueError("a regime classifier needs training runs of both outcomes")
        low, high = self.uncertain_p
        if not 0.0 <= low < high <= 1.0 or self.neighbours < 1:
            raise ValueError(f"bad regime settings: uncertain_p {self.uncertain_p}, "
                             f"neighbours {self.neighbours}")

    def p_union(self, x: np.ndarray) -> np.ndarray:
        """Probability of union at scaled features ``x`` (m, d), shape (m,)."""
        return union_probability(self.latent.predict(x))

    def near_boundary(self, p: np.ndarray) -> np.ndarray:
        """Whether each p_union lies inside :attr:`uncertain_p` (open interval)."""
        low, high = self.uncertain_p
        return (p > low) & (p < high)

    def neighbour_rows(self, x: np.ndarray) -> np.ndarray:
        """Rows of the :attr:`neighbours` nearest training runs of each outcome, shape (m, 2k).

        Distances are Euclidean in ``x`` divided by the classifier's length scales.
        """
        scale = self.latent.length_scale
        diff = (x[:, None, :] - self.latent.x_train[None, :, :]) / scale
        dist = np.einsum("mnd,mnd->mn", diff, diff)
        k = self.neighbours
        rows = []
        for outcome in (True, False):
            idx = np.flatnonzero(self.union == outcome)
            kk = min(k, idx.size)
            part = np.argpartition(dist[:, idx], kk - 1, axis=1)[:, :kk]
            rows.append(idx[part])
        return np.concatenate(rows, axis=1)

    def curves_on(self, rows: np.ndarray, days: np.ndarray) -> np.ndarray:
        """The training curves of ``rows`` (m, r) on ``days``, shape (m, r, len(days)).

        Linear interpolation on the simulated days; after them the runs' sigmoid fits.
        """
        days = np.asarray(days, dtype=float)
        sim = self.days
        inside = days <= sim[-1]
        out = np.empty(rows.shape + days.shape)
        if inside.any():
            d = days[inside]
            hi = np.clip(np.searchsorted(sim, d, side="left"), 1, sim.size - 1)
            lo = hi - 1
            w = np.clip((d - sim[lo]) / (sim[hi] - sim[lo]), 0.0, 1.0)
            c = self.curves[rows]
            out[..., inside] = c[..., lo] * (1.0 - w) + c[..., hi] * w
        if not inside.all():
            p = self.params[rows]
            out[..., ~inside] = sigmoid(days[~inside], p[..., 0, None], p[..., 1, None],
                                        p[..., 2, None])
        return out

    def widen(self, x: np.ndarray, days: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              t_heal_lower: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The band and t_heal interval of scenarios near the boundary, widened to cover the
        nearest training curves of both outcomes.

        Parameters
        ----------
        x : ndarray, shape (m, d)
            Scaled features of the scenarios near the boundary.
        days : ndarray, shape (T,)
            Days of the band.
        lower, upper : ndarray, shape (m, T)
            The predicted band.
        t_heal_lower : ndarray, shape (m,)
            Early bound of the predicted t_heal interval (NaN: open).

        Returns
        -------
        lower, upper : ndarray, shape (m, T)
        t_heal_lower, t_heal_upper : ndarray, shape (m,)
            Early bound: the earlier of the predicted one and the day the widened upper edge
            reaches 90 % on the simulated days; late bound: NaN (a stalled neighbour).
        """
        rows = self.neighbour_rows(x)
        near = self.curves_on(rows, days)
        new_lower = np.minimum(lower, near.min(axis=1))
        new_upper = np.maximum(upper, near.max(axis=1))
        early = first_crossing(self.days, self.curves[rows].max(axis=1), UNION_LEVEL_PERCENT)
        t_lower = np.fmin(t_heal_lower, early)
        return new_lower, new_upper, t_lower, np.full(t_lower.shape, np.nan)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for the model's ``.npz`` (keys prefixed :data:`REGIME_PREFIX`)."""
        arrays = self.latent.to_arrays(REGIME_PREFIX + "latent__")
        arrays.update({f"{REGIME_PREFIX}union": self.union.astype(float),
                       f"{REGIME_PREFIX}days": self.days,
                       f"{REGIME_PREFIX}curves": self.curves,
                       f"{REGIME_PREFIX}params": self.params})
        return arrays

    def settings(self) -> dict[str, object]:
        """What the ``.json`` side records (the arrays' meaning and the two settings)."""
        return {"uncertain_p": list(self.uncertain_p), "neighbours_per_outcome": self.neighbours,
                "n_train": self.latent.n_train, "n_union": int(self.union.sum())}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], settings: dict) -> RegimeClassifier:
        """Inverse of :meth:`to_arrays` with :meth:`settings` (raises ``KeyError`` or
        ``ValueError`` if inconsistent)."""
        low, high = (float(v) for v in settings["uncertain_p"])
        union = np.asarray(arrays[f"{REGIME_PREFIX}union"], dtype=float)
        if not np.all((union == 0.0) | (union == 1.0)):
            raise ValueError("regime labels must be 0 or 1")
        return cls(latent=NumpyGP.from_arrays(arrays, REGIME_PREFIX + "latent__"),
                   union=union.astype(bool),
                   days=np.asarray(arrays[f"{REGIME_PREFIX}days"], dtype=float),
                   curves=np.asarray(arrays[f"{REGIME_PREFIX}curves"], dtype=float),
                   params=np.asarray(arrays[f"{REGIME_PREFIX}params"], dtype=float),
                   uncertain_p=(low, high),
                   neighbours=int(settings["neighbours_per_outcome"]))
