"""``ratheal models``: the model store — list, show, rollback, add, history.

Reads JSON only (no scikit-learn); ``rollback`` and ``add`` load the model with numpy to check
it before it can answer queries.
"""

from pathlib import Path
from typing import Annotated, Any

import typer

from ratheal.cli.app import app
from ratheal.cli.options import FormatOpt, ModelDirOpt
from ratheal.cli.output import (
    emit_csv,
    emit_json,
    emit_record_csv,
    emit_rows,
    emit_table,
    emit_text,
    fmt,
    note,
)

__all__ = ["models_app", "list_models", "show_model", "rollback", "add_model", "history",
           "model_rows", "model_record", "model_table"]

models_app = typer.Typer(
    name="models",
    help=(
        "The model store: retrained surrogate models, the current one, rollback, history.\n\n"
        "Store folder: --model-dir, else $RATHEAL_HOME, else $XDG_DATA_HOME/ratheal, else "
        "~/.local/share/ratheal. The shipped model is the read-only fallback (id 'shipped').\n\n"
        "Example: ratheal models list"
    ),
    no_args_is_help=True,
)
app.add_typer(models_app, name="models")

def _store(model_dir: Path | None):
    from ratheal.surrogate.operations.model_store import ModelStore

    return ModelStore(model_dir)


def _meta_of(store, model_id: str) -> dict[str, Any]:
    import json

    stem = store.ref(model_id).stem
    try:
        return json.loads(stem.with_suffix(".json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _validation_summary(meta: dict[str, Any]) -> dict[str, Any] | None:
    val = (meta.get("metrics") or {}).get("validation")
    return (val or {}).get("summary") if val else None


def model_rows(store) -> list[dict[str, Any]]:
    """One dict per model of the store (oldest first), then the shipped model if installed."""
    from ratheal.surrogate.operations.model_store import SHIPPED_ID, shipped_ref

    pointer = store.read_pointer()
    current = pointer["model"] if pointer else (SHIPPED_ID if shipped_ref() else None)
    previous = pointer.get("previous") if pointer else None
    ids = store.model_ids() + ([SHIPPED_ID] if shipped_ref() is not None else [])
    rows = []
    for model_id in ids:
        meta = _meta_of(store, model_id)
        retrain = meta.get("retrain") or {}
        if model_id == current:
            status = "current"
        elif model_id == previous:
            status = "previous"
        elif model_id == SHIPPED_ID:
            status = "fallback"
        elif retrain.get("promoted") is False:
            status = "rejected"
        else:
            status = "stored"
        data = meta.get("training_data") or {}
        val = _validation_summary(meta)
        rows.append({
            "id": model_id,
            "status": status,
            "source": "shipped" if model_id == SHIPPED_ID else "store",
            "created_utc": meta.get("created_utc"),
            "training_runs": data.get("n_used"),
            "validation": None if val is None else {
                k: val.get(k) for k in ("n_scenarios", "median_max_abs_error_percent",
                                        "p90_max_abs_error_percent",
                                        "median_abs_t_heal_error_days", "band_coverage")},
            "retrain": None if not retrain else {
                k: retrain.get(k) for k in ("date_utc", "based_on", "plan", "runs_added",
                                            "promoted", "reason")},
            "path": str(store.ref(model_id).stem),
        })
    return rows


def _as_is(value: Any) -> Any:
    return value


def _or_dash(value: Any) -> Any:
    return "–" if value is None else value


def _yes_no(value: Any) -> str:
    return "–" if value is None else ("yes" if value else "no")


def _percent(value: Any) -> str:
    return fmt(value, ".1f", 100.0)


def _short(text: Any, width: int = 70) -> str:
    text = "" if text is None else str(text)
    return text if len(text) <= width else text[: width - 1] + "…"


def _two(value: Any) -> str:
    return fmt(value, ".2f")


#: Validation figures of ``models list``, in the order of its columns.
_VALIDATION_KEYS = ("median_max_abs_error_percent", "p90_max_abs_error_percent",
                    "median_abs_t_heal_error_days", "band_coverage")
#: Columns of ``models list``: CSV header, table label, table format.
LIST_COLUMNS = (
    ("id", "id", _as_is), ("status", "status", _as_is),
    ("created_utc", "created (UTC)", lambda v: v or "–"), ("training_runs", "runs", _or_dash),
    ("median_max_error_percent", "median max|ΔKc| %", _two),
    ("p90_max_error_percent", "p90 %", _two),
    ("median_t_heal_error_days", "median |Δt_heal| d", _two),
    ("band_coverage", "coverage %", _percent),
)
#: Columns of ``models history``: CSV header, table label, table format.
HISTORY_COLUMNS = (
    ("date_utc", "date (UTC)", _as_is), ("event", "event", _as_is),
    ("runs_added", "runs", _or_dash),
    ("promoted", "promoted", _yes_no), ("model", "model", lambda v: v or "–"),
    ("median_max_error_percent", "median max|ΔKc| %", _two),
    ("band_coverage", "coverage %", _percent), ("reason", "reason", _short),
)


def _emit_listing(output_format: str, columns: tuple, rows: list[list[Any]], empty: str) -> bool:
    """CSV (one line per row) or an aligned table (``empty`` if there are no rows); whether a
    table with rows was printed."""
    if output_format == "csv":
        emit_csv([c[0] for c in columns], rows)
        return False
    if not rows:
        emit_text(empty)
        return False
    emit_rows([c[1] for c in columns],
              [[form(v) for (_, _, form), v in zip(columns, row, strict=True)] for row in rows])
    return True


@models_app.command("list")
def list_models(model_dir: ModelDirOpt = None, output_format: FormatOpt = "table") -> None:
    """List the models of the store and the shipped fallback, with their validation figures.

    Status: current (answers queries), previous (what `rollback` goes back to), rejected (a
    retrain kept it out), stored, fallback (the shipped model, used when the store has none).

    Example: ratheal models list --format json
    """
    store = _store(model_dir)
    rows = model_rows(store)
    current = next((r["id"] for r in rows if r["status"] == "current"), None)
    if output_format == "json":
        emit_json({"store": str(store.root), "current": current, "models": rows})
        return
    rows = [[r["id"], r["status"], r["created_utc"], r["training_runs"],
             *((r["validation"] or {}).get(k) for k in _VALIDATION_KEYS)] for r in rows]
    if not _emit_listing(output_format, LIST_COLUMNS, rows,
                         f"no models in {store.root} and no shipped model"):
        return
    note(f"store: {store.root}")


def _file_info(path: Path) -> dict[str, Any]:
    import hashlib

    data = path.read_bytes()
    return {"path": str(path), "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def model_record(store: Any, ref: Any) -> dict[str, Any]:
    """``models show --format json``: a model's files, training data, fit, band, validation."""
    meta = _meta_of(store, ref.id)
    status = next((r["status"] for r in model_rows(store) if r["id"] == ref.id), "stored")
    metrics = meta.get("metrics") or {}
    val = metrics.get("validation") or {}
    data = meta.get("training_data") or {}
    return {
        "id": ref.id,
        "status": status,
        "source": ref.source,
        "path": str(ref.stem),
        "created_utc": meta.get("created_utc"),
        "ratheal_version": meta.get("ratheal_version"),
        "code_revision": meta.get("code_revision"),
        "training_data": {k: data.get(k) for k in ("source", "sha256", "n_rows", "n_used",
                                                   "n_failed")},
        "settings": meta.get("settings"),
        "band": {k: (meta.get("band") or {}).get(k) for k in ("inflation", "floor_sd_percent",
                                                            "loo_coverage")},
        "loo": {name: {k: m.get(k) for k in ("q2", "rmse")}
                for name, m in (metrics.get("loo") or {}).items()},
        "validation": val.get("summary"),
        "meets_targets": val.get("meets_targets"),
        "retrain": meta.get("retrain"),
        "files": {"npz": _file_info(ref.stem.with_suffix(".npz")),
                  "json": _file_info(ref.stem.with_suffix(".json"))},
    }


def model_table(record: dict[str, Any]) -> list[tuple[str, str]]:
    """The table output of ``models show``: one line per part of :func:`model_record`."""
    d, band, v = record["training_data"], record["band"], record["validation"] or {}
    rows = [("id", f"{record['id']} ({record['status']})"), ("path", record["path"]),
            ("created", str(record["created_utc"])),
            ("ratheal", f"{record['ratheal_version']} ({record['code_revision']})"),
            ("training data", f"{d['n_used']} of {d['n_rows']} runs, sha256 "
                              f"{str(d['sha256'])[:12]}…, {d['source']}")]
    rows += [(f"LOO {name}", f"Q² {fmt(m.get('q2'), '.4f')}, RMSE {fmt(m.get('rmse'), '.3g')}")
             for name, m in record["loo"].items()]
    rows.append(("band", f"inflation {fmt(band['inflation'], '.3f')}, floor "
                         f"{fmt(band['floor_sd_percent'], '.3f')} %"))
    if v:
        rows.append(("validation", f"{v.get('n_scenarios')} runs: median max |ΔKc| "
                                   f"{fmt(v.get('median_max_abs_error_percent'), '.2f')} %, p90 "
                                   f"{fmt(v.get('p90_max_abs_error_percent'), '.2f')} %, median "
                                   f"|Δt_heal| {fmt(v.get('median_abs_t_heal_error_days'), '.2f')}"
                                   f" d, coverage {fmt(v['band_coverage'], '.1f', 100.0)} %"))
    else:
        rows.append(("validation", "none stored"))
    retrain = record["retrain"]
    if retrain:
        verdict = "promoted" if retrain.get("promoted") else "not promoted"
        rows.append(("retrain", f"{retrain.get('date_utc')}: {retrain.get('runs_added')} runs "
                                f"added (plan {retrain.get('plan')}), based on "
                                f"{retrain.get('based_on')}; {verdict}"))
        rows.append(("reason", str(retrain.get("reason"))))
    return rows


@models_app.command("show")
def show_model(
    model_id: Annotated[str | None, typer.Argument(
        metavar="[ID]",
        help="Model id (default: the current one; 'shipped' for the shipped model).")]
    = None,
    model_dir: ModelDirOpt = None,
    output_format: FormatOpt = "table",
) -> None:
    """Details of one model: training data, fit, band, validation, how it was retrained.

    Example: ratheal models show --format json
    """
    store = _store(model_dir)
    ref = store.ref(model_id) if model_id is not None else store.current()
    record = model_record(store, ref)
    if output_format == "json":
        emit_json(record)
    elif output_format == "csv":
        emit_record_csv(record)
    else:
        emit_table(model_table(record))


def _predecessor(store, model_id: str) -> str | None:
    """The model that was current before ``model_id`` was last promoted (from the history)."""
    for entry in reversed(store.history()):
        if entry.get("event") == "retrain" and entry.get("promoted") and \
                entry.get("model") == model_id:
            return entry.get("based_on")
        if entry.get("event") == "add" and entry.get("activated") and \
                entry.get("model") == model_id:
            return entry.get("was")
    return None


@models_app.command("rollback")
def rollback(
    model_id: Annotated[str | None, typer.Argument(
        metavar="[ID]",
        help="Model to make current (default: the previous one, i.e. the model that "
             "was current before the current one was promoted).")] = None,
    model_dir: ModelDirOpt = None,
    output_format: FormatOpt = "table",
) -> None:
    """Make another model current, atomically (queries switch at once).

    Refused while a retrain holds the store's lock. Each rollback is a line in the history.

    Example: ratheal models rollback            # back to the previous model
    """
    from ratheal.fe_core.errors import InputError
    from ratheal.surrogate.operations.model_store import utc_now

    store = _store(model_dir)
    with store.lock("models rollback"):
        pointer = store.read_pointer()
        was = pointer["model"] if pointer else None
        target = model_id if model_id is not None else (pointer or {}).get("previous")
        if target is None:
            raise InputError("nothing to roll back to: the store has no previous model (give an "
                             "id, see `ratheal models list`)")
        store.ref(target)  # an unknown id is bad input
        if target == was:
            raise InputError(f"{target} is already the current model")
        new = store.switch(target, previous=_predecessor(store, target))
        entry = {"event": "rollback", "date_utc": utc_now(), "model": target, "was": was,
                 "previous": new["previous"]}
        store.append_history(entry)
    if output_format == "json":
        emit_json(entry)
    elif output_format == "csv":
        emit_record_csv(entry)
    else:
        typer.echo(f"current model: {target} (was {was or 'the shipped fallback'}); rollback "
                   f"again goes to {new['previous'] or 'nothing'}")


@models_app.command("add")
def add_model(
    stem: Annotated[Path, typer.Argument(
        metavar="STEM", help="A model made by `ratheal train --out STEM`.")],
    activate: Annotated[bool, typer.Option("--activate", help="Also make it current.")] = False,
    model_dir: ModelDirOpt = None,
    output_format: FormatOpt = "table",
) -> None:
    """Copy a trained model (STEM.npz + STEM.json) into the store, optionally as current.

    Example: ratheal train --out /tmp/m && ratheal models add /tmp/m --activate
    """
    from ratheal.surrogate.operations.model_store import utc_now

    store = _store(model_dir)
    with store.lock("models add"):
        was = store.current_id()
        ref = store.add(stem)
        if activate:
            store.switch(ref.id)
        entry = {"event": "add", "date_utc": utc_now(), "model": ref.id, "from": str(stem),
                 "activated": activate, "was": was}
        store.append_history(entry)
    if output_format == "json":
        emit_json(entry | {"path": str(ref.stem)})
    elif output_format == "csv":
        emit_record_csv(entry | {"path": str(ref.stem)})
    else:
        typer.echo(f"added {ref.id} ({ref.stem})" + (" as the current model" if activate else ""))


@models_app.command("history")
def history(
    last: Annotated[int | None, typer.Option(
        "--last", metavar="N", help="Only the last N entries.")] = None,
    model_dir: ModelDirOpt = None,
    output_format: FormatOpt = "table",
) -> None:
    """The retrain history: one entry per retrain, rollback or added model, oldest first.

    The file itself is ROOT/history.jsonl (one JSON object per line; see docs/CLI.md §9).

    Example: ratheal models history --last 7
    """
    from ratheal.fe_core.errors import InputError

    if last is not None and last < 1:
        raise InputError(f"--last must be >= 1, got {last}")
    store = _store(model_dir)
    entries = store.history()
    if last is not None:
        entries = entries[-last:]
    if output_format == "json":
        emit_json({"store": str(store.root), "entries": entries})
        return
    rows = [[e.get("date_utc"), e.get("event"), e.get("runs_added"), e.get("promoted"),
             e.get("model"), *(((e.get("metrics") or {}).get("candidate") or {}).get(k)
                               for k in ("median_max_abs_error_percent", "band_coverage")),
             e.get("reason")] for e in entries]
    _emit_listing(output_format, HISTORY_COLUMNS, rows, f"no history yet in {store.history_path}")
