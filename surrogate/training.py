"""Training: table → fitted GPs → calibrated band → metrics → :class:`SurrogateModel` (+ files).

Training side: imports scikit-learn (through :mod:`.estimator`) and pandas (through
:mod:`.table`).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ratheal.fe_core.errors import RathealError
from ratheal.surrogate.artifact import FORMAT_VERSION, save_model
from ratheal.surrogate.band import (
    Z95,
    choose_inflation,
    fit_residual_sd,
    kc_band,
    natural_params,
    required_inflation,
    t_heal_interval,
)
from ratheal.surrogate.fidelity import curve_fidelity, loo_metrics, summarize, validate
from ratheal.surrogate.model import T_HEAL_SEARCH_FACTOR, SurrogateModel
from ratheal.surrogate.sigmoid import HEAL_LEVEL_PERCENT, t_heal_sigmoid
from ratheal.surrogate.table import CurveTable, curve_table
from ratheal.surrogate.transforms import OUTPUT_NAMES

__all__ = ["train_surrogate", "train", "provenance", "code_revision", "TARGET_COVERAGE"]

#: Share of held-out FE curve points the calibrated band should contain.
TARGET_COVERAGE = 0.95


def code_revision() -> str | None:
    """``git rev-parse HEAD`` of the source tree (``+dirty`` if tracked files changed), or None."""
    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "") if rev else None


def provenance() -> dict[str, Any]:
    """ratheal version, package versions and code revision of the training process."""
    from importlib.metadata import PackageNotFoundError, version

    def ver(name: str) -> str | None:
        try:
            return version(name)
        except PackageNotFoundError:
            return None

    return {
        "ratheal_version": ver("ratheal") or "0+unknown",
        "code_revision": code_revision(),
        "package_versions": {
            "python": platform.python_version(),
            **{name: ver(name) for name in ("numpy", "scipy", "scikit-learn", "pandas",
                                            "pyarrow")},
        },
    }


def _common_days(data: CurveTable) -> np.ndarray:
    first = data.days[0]
    if all(d.shape == first.shape and np.array_equal(d, first) for d in data.days):
        return first.copy()
    horizon = max(float(d.max()) for d in data.days)
    return np.arange(0.0, np.floor(horizon) + 1.0)


def _loo_curve_records(data, y_loo, y_sd_loo, band) -> list[dict[str, Any]]:
    means, lowers, uppers, t_lo, t_hi = [], [], [], [], []
    for i, d in enumerate(data.days):
        ym, ys = y_loo[i : i + 1], y_sd_loo[i : i + 1]
        m, lo, hi, _ = kc_band(d, ym, ys, **band)
        early, late = t_heal_interval(ym, ys, horizon=T_HEAL_SEARCH_FACTOR * float(d.max()),
                                      level=HEAL_LEVEL_PERCENT, **band)
        means.append(m[0])
        lowers.append(lo[0])
        uppers.append(hi[0])
        t_lo.append(early[0])
        t_hi.append(late[0])
    t_pred = t_heal_sigmoid(y_loo[:, 0], y_loo[:, 1], y_loo[:, 2], HEAL_LEVEL_PERCENT)
    return curve_fidelity(data.days, data.kc, means, lowers, uppers, data.t_heal, t_pred,
                          np.array(t_lo), np.array(t_hi))


def train_surrogate(
    training: Any,
    *,
    validation: Any = None,
    estimator: Any = None,
    target_coverage: float = TARGET_COVERAGE,
    return_estimator: bool = False,
) -> SurrogateModel | tuple[SurrogateModel, Any]:
    """Fit the surrogate on a training table and calibrate and measure it.

    Parameters
    ----------
    training : path, DataFrame or CurveTable
        Training table (rows with status "done" and a sigmoid fit are used).
    validation : path, DataFrame or CurveTable, optional
        Held-out validation table; its fidelity figures are stored with the model.
    estimator : GPSurrogate, optional
        Unfitted estimator with the settings to use (default ``GPSurrogate()``).
    target_coverage : float
        Coverage of held-out (leave-one-out) FE curve points the band is calibrated to.
    return_estimator : bool
        Also return the fitted :class:`~ratheal.surrogate.estimator.GPSurrogate`.

    Returns
    -------
    SurrogateModel or (SurrogateModel, GPSurrogate)
        With ``metadata`` holding provenance, settings, kernels, band calibration and metrics.
    """
    from sklearn.base import clone

    from ratheal.surrogate.estimator import GPSurrogate

    data = curve_table(training, require_fit=True)
    if len(data) < 5:
        raise RathealError(f"training table {data.source} has only {len(data)} usable runs")
    est = clone(estimator) if estimator is not None else GPSurrogate()
    est.fit(data.inputs, data.params)
    transforms = est.output_transforms_

    # Band: floor from the FE curves' own sigmoid misfit; inflation from closed-form LOO.
    floor = fit_residual_sd(data.days, data.kc, data.params)
    z_loo, s_loo = est.loo_transformed()
    y_loo, y_sd_loo = natural_params(z_loo, s_loo, transforms)
    needed = required_inflation(data.days, data.kc, y_loo, y_sd_loo, floor_sd=floor)
    try:
        inflation = choose_inflation(needed, target_coverage)
    except ValueError as exc:
        raise RathealError(f"cannot calibrate the band on {data.source}: {exc}") from exc
    band = {"inflation": inflation, "floor_sd": floor, "z": Z95}
    loo_records = _loo_curve_records(data, y_loo, y_sd_loo, band)

    days = _common_days(data)
    settings = {k: list(v) if isinstance(v, tuple) else v for k, v in est.get_params().items()}
    settings["target_coverage"] = target_coverage
    settings_text = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    gps = est.to_numpy()
    prov = provenance()
    metadata: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        **prov,
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "training_data": data.summary(),
        "settings": settings,
        "settings_hash": hashlib.sha256(settings_text.encode()).hexdigest()[:16],
        "kernels": {
            name: {**info, **gp.describe()}
            for (name, info), gp in zip(est.hyperparameters().items(), gps, strict=True)
        },
        "band": {
            "method": "delta method on the GP posterior of ("
                      + ", ".join(name if t == "identity" else f"{t} {name}"
                                  for name, t in zip(OUTPUT_NAMES, transforms, strict=True))
                      + "), sd = sqrt(inflation² · var_param + floor²), band = mean ± z · sd",
            "z": Z95,
            "inflation": inflation,
            "floor_sd_percent": floor,
            "calibration": "closed-form leave-one-out on the training set (hyper-parameters "
                           "at their fitted values)",
            "target_coverage": target_coverage,
            "loo_coverage": summarize(loo_records)["band_coverage"],
        },
        "metrics": {
            "loo": loo_metrics(data.params, z_loo, transforms),
            "loo_curves": summarize(loo_records),
            "validation": None,
        },
    }
    model = SurrogateModel(
        gps=tuple(gps),
        input_features=est.input_features_,
        feature_bounds=est.feature_bounds_,
        output_transforms=transforms,
        band_inflation=inflation,
        band_floor_sd=floor,
        days=days,
        horizon_days=float(max(float(d.max()) for d in data.days)),
        metadata=metadata,
    )
    if validation is not None:
        model.metadata["metrics"]["validation"] = validate(model, validation)
    return (model, est) if return_estimator else model


def train(
    data: Any,
    out: str | os.PathLike | None = None,
    *,
    validation: Any = None,
    **settings: Any,
) -> tuple[SurrogateModel, tuple[Path, Path]]:
    """Train on ``data``, write ``out`` (.npz + .json; default: the shipped model's place).

    ``settings`` are :class:`~ratheal.surrogate.estimator.GPSurrogate` parameters.
    """
    from ratheal.surrogate.estimator import GPSurrogate

    model = train_surrogate(data, validation=validation, estimator=GPSurrogate(**settings))
    paths = save_model(model, out)
    model.path = str(paths[1].with_suffix(""))
    return model, paths
