"""The model that answers the service's requests, hot-swapped when the store's pointer moves.

Each request asks :meth:`ModelHolder.current` once and computes its whole answer with the
:class:`Served` model it gets, so one answer is always computed by one model. Following the
model store (the default), :meth:`~ModelHolder.current` costs one ``stat`` of the store's
``current`` pointer file (:mod:`ratheal.surrogate.operations.model_store`): when its identity,
size or modification time changes, the pointer is read, the model it names is loaded in full
(:func:`~ratheal.surrogate.query.artifact.load_model` checks the format version and the arrays'
hash) and asked for a probe prediction, and only then replaces the one serving (one reference
assignment). A model that fails any of this is refused with a log line and the old one keeps
answering; the refused pointer is not tried again until it changes. A model pinned by
``--model`` is never swapped.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ratheal.cli.serve.cache import AnswerCache
from ratheal.fe_core.errors import InputError, RathealError
from ratheal.fe_core.scenario import VALIDITY_RANGE
from ratheal.surrogate.operations.model_store import ModelRef, ModelStore, utc_now
from ratheal.surrogate.query.artifact import clear_cache, load_model, model_paths
from ratheal.surrogate.query.model import SurrogateModel

__all__ = ["Served", "ModelHolder", "probe_inputs", "check_model", "LOGGER_NAME",
           "configure_logging"]

#: Name of the service's logger (swaps, refusals, errors).
LOGGER_NAME = "ratheal.serve"
log = logging.getLogger(LOGGER_NAME)


def configure_logging() -> None:
    """Log the service's lines (swaps, refusals, errors) to stderr with a UTC time stamp."""
    if log.handlers:
        return
    handler = logging.StreamHandler()
    formatter = logging.Formatter("%(asctime)s %(levelname)s ratheal.serve[%(process)d]: "
                                  "%(message)s", "%Y-%m-%dT%H:%M:%SZ")
    formatter.converter = time.gmtime
    handler.setFormatter(formatter)
    log.addHandler(handler)
    log.setLevel(logging.INFO)


def probe_inputs() -> np.ndarray:
    """The probe scenario a new model must answer before it serves: the centre of the
    paper's validity range (bodyweight, Kax, gap), shape (1, 3)."""
    return np.array([[sum(VALIDITY_RANGE[name]) / 2.0 for name in
                      ("bodyweight_g", "kax_n_per_mm", "gap_mm")]])


def check_model(model: SurrogateModel) -> None:
    """Raise :class:`RathealError` unless ``model`` gives a finite probe answer.

    The probe is :func:`probe_inputs` on the model's own days: mean curve and band finite,
    of one row per scenario and one column per day, and the band around the mean.
    """
    days = np.asarray(model.days, dtype=float)
    try:
        out = model.evaluate(probe_inputs(), days)
        curves = [np.asarray(out[k], dtype=float) for k in ("kc_mean", "kc_lower", "kc_upper")]
    except Exception as exc:  # noqa: BLE001 - any failure of a new model refuses it
        raise RathealError(f"the probe prediction fails ({type(exc).__name__}: {exc})") from None
    if any(c.shape != (1, days.size) or not np.isfinite(c).all() for c in curves):
        raise RathealError("the probe prediction is not a finite curve on the model's days")
    if not (curves[1] <= curves[0] + 1e-9).all() or not (curves[0] <= curves[2] + 1e-9).all():
        raise RathealError("the probe prediction's band does not enclose its mean")


@dataclass(frozen=True)
class Served:
    """A loaded, checked model and what identifies it in the answers.

    Attributes
    ----------
    model : SurrogateModel
    origin : dict
        ``{"id": ..., "source": ...}`` as ``ratheal predict`` reports it (``id`` is None for a
        model file given by path).
    label : str
        The name every response carries (header ``X-Ratheal-Model``): the id, or
        ``file:PATH`` for a model file.
    loaded_utc : str
        When this process started serving it.
    answers : AnswerCache
        Encoded answers of this model to repeated queries (empty for a newly served model).
    """

    model: SurrogateModel
    origin: dict[str, Any]
    label: str
    loaded_utc: str = field(default_factory=utc_now)
    answers: AnswerCache = field(default_factory=AnswerCache, repr=False, compare=False)


def _pointer_key(path: Path) -> tuple[int, int, int] | None:
    """Identity, modification time and size of the pointer file (None: no pointer)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def _load_checked(ref: ModelRef) -> SurrogateModel:
    model = load_model(ref.stem)
    check_model(model)
    return model


class ModelHolder:
    """The served model: the store's current one (followed), or one pinned model.

    Parameters
    ----------
    store : ModelStore, optional
        The store to follow (default: :meth:`ModelStore.default`). Ignored when ``pinned``.
    pinned : str, optional
        A store model id or a model file (stem, ``.npz`` or ``.json``) to serve instead,
        never swapped.

    Raises
    ------
    RathealError
        If there is no model to start with, or it does not load or fails the probe.
    """

    def __init__(self, store: ModelStore | None = None, pinned: str | None = None) -> None:
        self.store = store if store is not None else ModelStore.default()
        self.follows_store = pinned is None
        self._lock = threading.Lock()
        self.swaps = 0
        self.refusals = 0
        if pinned is not None:
            ref = self._pinned_ref(pinned)
            self._served = self._make_served(ref, _load_checked(ref))
            self._key: tuple[int, int, int] | None = None
            return
        self._key = _pointer_key(self.store.pointer_path)
        ref = self.store.current()
        self._served = self._make_served(ref, _load_checked(ref))

    def _pinned_ref(self, pinned: str) -> ModelRef:
        """A model file if ``pinned`` names one, else a model id of the store."""
        npz, json_file = model_paths(pinned)
        if npz.is_file() or json_file.is_file() or os.sep in pinned:
            return ModelRef(None, json_file.with_suffix(""), "file")
        try:
            return self.store.ref(pinned)
        except InputError as exc:
            raise InputError(f"--model: {exc}; or give a model file (stem, .npz or .json)"
                             ) from None

    @staticmethod
    def _make_served(ref: ModelRef, model: SurrogateModel) -> Served:
        label = ref.id if ref.id is not None else f"file:{ref.stem}"
        return Served(model=model, origin={"id": ref.id, "source": ref.source}, label=label)

    def current(self) -> Served:
        """The model to compute one whole answer with (swapped first if the pointer moved)."""
        if self.follows_store:
            key = _pointer_key(self.store.pointer_path)
            if key != self._key:
                self._follow(key)
        return self._served

    def _follow(self, key: tuple[int, int, int] | None) -> None:
        with self._lock:
            if key == self._key:  # another thread has just handled this pointer
                return
            old = self._served
            try:
                ref = self.store.current()
                if ref.id == old.origin["id"] and ref.source == old.origin["source"]:
                    self._key = key
                    return
                # The artifact module keeps every model it loaded; a server that swaps every
                # night would keep them all. The served one is held here, so forget the rest.
                clear_cache()
                model = _load_checked(ref)
            except Exception as exc:  # noqa: BLE001 - a bad new model never stops the server
                self._key = key
                self.refusals += 1
                log.warning("refused the new current model of %s: %s; still serving %s",
                            self.store.root, " ".join(str(exc).split()), old.label)
                return
            self._served = self._make_served(ref, model)
            self._key = key
            self.swaps += 1
            log.info("now serving model %s (was %s)", self._served.label, old.label)
