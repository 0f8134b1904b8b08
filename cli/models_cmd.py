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
    from ratheal.surrogate.model_store import ModelStore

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
    from ratheal.surrogate.model_store import SHIPPED_ID, shipped_ref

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
    header = ["id", "status", "created_utc", "training_runs", "median_max_error_percent",
              "p90_max_error_percent", "median_t_heal_error_days", "band_coverage"]
    table = []
    for r in rows:
        v = r["validation"] or {}
        table.append([r["id"], r["status"], r["created_utc"], r["training_runs"],
                      v.get("median_max_abs_error_percent"), v.get("p90_max_abs_error_percent"),
                      v.get("median_abs_t_heal_error_days"), v.get("band_coverage")])
    if output_format == "csv":
        emit_csv(header, table)
        return
    if not rows:
        typer.echo(f"no models in {store.root} and no shipped model")
        return
    emit_rows(["id", "status", "created (UTC)", "runs", "median max|ΔKc| %", "p90 %",
               "median |Δt_heal| d", "coverage %"],
              [[t[0], t[1], t[2] or "–", t[3] if t[3] is not None else "–", fmt(t[4], ".2f"),
                fmt(t[5], ".2f"), fmt(t[6], ".2f"), fmt(t[7], ".1f", 100.0)] for t in table])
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
    model_id: Annotated[str | None, typer.Argument(metavar="[ID]",
                                                   help="Model id (default: the current one; "
                                                        "'shipped' for the shipped model).")]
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
        metavar="[ID]", help="Model to make current (default: the previous one, i.e. the model "
                             "that was current before the current one was promoted).")] = None,
    model_dir: ModelDirOpt = None,
    output_format: FormatOpt = "table",
) -> None:
    """Make another model current, atomically (queries switch at once).

    Refused while a retrain holds the store's lock. Each rollback is a line in the history.

    Example: ratheal models rollback            # back to the previous model
    """
    from ratheal.fe_core.errors import InputError
    from ratheal.surrogate.model_store import utc_now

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
    stem: Annotated[Path, typer.Argument(metavar="STEM",
                                         help="A model made by `ratheal train --out STEM`.")],
    activate: Annotated[bool, typer.Option("--activate", help="Also make it current.")] = False,
    model_dir: ModelDirOpt = None,
    output_format: FormatOpt = "table",
) -> None:
    """Copy a trained model (STEM.npz + STEM.json) into the store, optionally as current.

    Example: ratheal train --out /tmp/m && ratheal models add /tmp/m --activate
    """
    from ratheal.surrogate.model_store import utc_now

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
    last: Annotated[int | None, typer.Option("--last", metavar="N",
                                             help="Only the last N entries.")] = None,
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
    header = ["date_utc", "event", "runs_added", "promoted", "model", "median_max_error_percent",
              "band_coverage", "reason"]
    rows = []
    for e in entries:
        cand = ((e.get("metrics") or {}).get("candidate") or {})
        rows.append([e.get("date_utc"), e.get("event"), e.get("runs_added"), e.get("promoted"),
                     e.get("model"), cand.get("median_max_abs_error_percent"),
                     cand.get("band_coverage"), e.get("reason")])
    if output_format == "csv":
        emit_csv(header, rows)
        return
    if not rows:
        typer.echo(f"no history yet in {store.history_path}")
        return
    emit_rows(["date (UTC)", "event", "runs", "promoted", "model", "median max|ΔKc| %",
               "coverage %", "reason"],
              [[r[0], r[1], "–" if r[2] is None else r[2],
                "–" if r[3] is None else ("yes" if r[3] else "no"), r[4] or "–", fmt(r[5], ".2f"),
                fmt(r[6], ".1f", 100.0), _short(r[7])] for r in rows])


def _short(text: Any, width: int = 70) -> str:
    text = "" if text is None else str(text)
    return text if len(text) <= width else text[: width - 1] + "…"
