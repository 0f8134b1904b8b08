"""ratheal.surrogate — Gaussian-process surrogate of the FE healing model, and ``predict()``.

Query side (imported here; needs only numpy and json): :func:`predict`, :class:`Prediction`,
:func:`load_model`, :func:`save_model`, :class:`SurrogateModel`.

Training side (imported on first use, since it pulls in scikit-learn, SciPy and pandas):
:class:`GPSurrogate`, :func:`train`, :func:`train_surrogate`, :func:`validate`,
:func:`load_table`, :func:`curve_table`.

Modules: ``transforms`` (input features, output transforms), ``sigmoid_batch`` (the curves'
sigmoid fits; the sigmoid itself is ``ratheal.fe_core.curves``), ``gp_numpy`` (exported
GP + numpy predictor), ``band`` (band, calibration, t_heal interval), ``model``
(:class:`SurrogateModel`), ``artifact`` (files), ``prediction``, ``fidelity`` (validation
metrics), ``estimator`` (scikit-learn), ``table`` (training tables), ``training``,
``model_store`` (retrained models, the ``current`` pointer, history: :class:`ModelStore`),
``active`` (active learning), ``retrain`` (the nightly job:
``ratheal.surrogate.retrain.retrain``).
See ``docs/SURROGATE.md`` and ``docs/CLI.md`` (retraining and the model store).
"""

from __future__ import annotations

from ratheal.fe_core.lazy import lazy_exports
from ratheal.surrogate.artifact import FORMAT_VERSION, load_model, save_model
from ratheal.surrogate.model import SurrogateModel
from ratheal.surrogate.prediction import Prediction, predict

__all__ = [
    "predict",
    "Prediction",
    "load_model",
    "save_model",
    "SurrogateModel",
    "FORMAT_VERSION",
    "GPSurrogate",
    "train",
    "train_surrogate",
    "validate",
    "load_table",
    "curve_table",
    "ModelStore",
]

_LAZY = {
    "GPSurrogate": "ratheal.surrogate.estimator",
    "train": "ratheal.surrogate.training",
    "train_surrogate": "ratheal.surrogate.training",
    "validate": "ratheal.surrogate.fidelity",
    "load_table": "ratheal.surrogate.table",
    "curve_table": "ratheal.surrogate.table",
    "ModelStore": "ratheal.surrogate.model_store",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, __all__)
