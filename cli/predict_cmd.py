"""``ratheal predict``, ``ratheal train`` and ``ratheal validate``: the surrogate's commands.

``predict`` answers from the exported surrogate and imports only numpy (no scikit-learn, SciPy,
pandas or matplotlib unless ``--plot``/``--verify`` ask for them), so that it starts at once.
Inputs are taken as text and validated here, so that every bad value gives one error line and
exit code 2 (:class:`~ratheal.fe_core.errors.InputError`).
"""

from __future__ import annotations

import inspect
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from ratheal.cli.app import app

if TYPE_CHECKING:  # pragma: no cover
    from ratheal.surrogate.prediction import Prediction

__all__ = ["predict_command", "train_command", "validate_command", "parse_days", "FORMATS",
           "write_prediction_csv", "required_positive"]

#: Output formats of ``ratheal predict``.
FORMATS = ("table", "json", "csv")
#: Rows shown by the table format when no ``--days`` are given (weekly).
TABLE_STEP_DAYS = 7
#: Most days ``--days`` may ask for.
MAX_DAYS = 100_000


ModelDirOpt = Annotated[
    Path | None,
    typer.Option(
        "--model-dir", metavar="DIR",
        help="Model store whose current model answers (default: $RATHEAL_HOME, else "
             "$XDG_DATA_HOME/ratheal, else ~/.local/share/ratheal; the shipped model if the "
             "store has none).",
    ),
]


def _model_and_origin(model: Path | None, model_dir: Path | None):
    """The surrogate to use and where it came from: --model, else the store's current model,
    else the shipped one."""
    from ratheal.surrogate.artifact import load_model

    if model is not None:
        if model_dir is not None:
            raise _input_error("give --model or --model-dir, not both")
        return load_model(model), {"id": None, "source": "file"}
    from ratheal.surrogate.model_store import ModelStore

    ref = ModelStore(model_dir).current()
    return load_model(ref.stem), {"id": ref.id, "source": ref.source}


def _input_error(message: str) -> Exception:
    from ratheal.fe_core.errors import InputError

    return InputError(message)


def required_positive(option: str, value: str | None) -> float:
    """``value`` as a float > 0, or :class:`InputError` naming ``option`` (also if missing)."""
    from ratheal.fe_core.errors import require_positive

    if value is None:
        raise _input_error(f"{option} is required")
    return require_positive(option, value)


def parse_days(text: str, option: str = "--days") -> list[float]:
    """Parse ``--days``: comma-separated numbers and inclusive ranges ``start:stop[:step]``.

    Examples: ``"0,7,14,28"``, ``"0:84:7"``, ``"0:28,42,84"``. ``option`` is the name the error
    messages give the value (the service's query parameter is ``days``).
    """
    days: list[float] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if ":" in part:
                bits = [float(b) for b in part.split(":")]
                if len(bits) not in (2, 3):
                    raise ValueError
                start, stop = bits[0], bits[1]
                step = bits[2] if len(bits) == 3 else 1.0
                if not step > 0 or stop < start:
                    raise ValueError
                n = int((stop - start) / step + 1e-9)
            else:
                start, step, n = float(part), 0.0, 0
        except (ValueError, OverflowError):
            raise _input_error(
                f"{option}: cannot read {part!r} (use numbers like 0,7,14 or ranges like 0:84:7)"
            ) from None
        if n + 1 + len(days) > MAX_DAYS:
            raise _input_error(f"{option}: more than {MAX_DAYS} days")
        days.extend(start + step * k for k in range(n + 1))
    if not days:
        raise _input_error(f"{option}: no days given")
    return days


def _fmt(value: float | None, spec: str = ".1f") -> str:
    import math

    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def _fe_simulate():
    """The FE simulator's entry point ``ratheal.fe_core.simulate``, or a clear error."""
    import importlib

    try:
        fn = importlib.import_module("ratheal.fe_core").simulate
    except (ImportError, AttributeError) as exc:
        fn, reason = None, f"{type(exc).__name__}: {exc}"
    if not callable(fn):
        from ratheal.fe_core.errors import RathealError

        raise RathealError(
            "--verify needs the FE simulator ratheal.fe_core.simulate, which this installation "
            f"does not have ({reason}); run without --verify"
        )
    return fn


def _fe_t_heal(days: Any, kc: Any, result: Any) -> tuple[float, str]:
    """FE time to heal by the dataset's rule (sigmoid fit), or the curve's own 90 % day."""
    import math

    try:
        from ratheal.training_data.fitting import fit_sigmoid

        fit = fit_sigmoid(days, kc)
        return float(fit.t_heal_days), "sigmoid fit of the FE curve"
    except Exception:  # noqa: BLE001 - fitting is optional here; fall back to the raw curve
        day = result.day_of_kc(90.0) if hasattr(result, "day_of_kc") else None
        return (math.nan if day is None else float(day)), "first day the FE curve reaches 90 %"


def _warn_if_settings_differ(model: Any) -> None:
    """Warn when the FE settings of --verify differ from those of the training runs."""
    from ratheal.surrogate.prediction import default_settings_hash, training_settings_hashes

    used = training_settings_hashes(model)
    mine = default_settings_hash()
    if used and mine not in used:
        typer.echo(f"warning: --verify runs the FE model with the default settings ({mine}); "
                   f"the training runs used {', '.join(used)}", err=True)


def _verify(prediction: Prediction, model: Any) -> dict[str, Any]:
    """Run the FE model on the predicted scenario and measure the deviation."""
    import numpy as np

    from ratheal.fe_core.scenario import Scenario
    from ratheal.surrogate.fidelity import curve_fidelity

    simulate = _fe_simulate()
    scenario = Scenario(prediction.bodyweight_g, prediction.kax_n_per_mm, prediction.gap_mm)
    _warn_if_settings_differ(model)
    kwargs: dict[str, Any] = {}
    if "progress" in inspect.signature(simulate).parameters:
        def progress(day: int, days: int) -> None:
            typer.echo(f"\rverify: FE day {day}/{days}", err=True, nl=day >= days)

        kwargs["progress"] = progress
    result = simulate(scenario, **kwargs)
    days = np.asarray(result.days, dtype=float)
    kc_fe = np.asarray(result.kc_percent, dtype=float)
    t_fe, rule = _fe_t_heal(days, kc_fe, result)
    inputs = np.array([[scenario.bodyweight_g, scenario.kax_n_per_mm, scenario.gap_mm]])
    out = model.evaluate(inputs, days)
    record = curve_fidelity([days], [kc_fe], out["kc_mean"], out["kc_lower"], out["kc_upper"],
                            np.array([t_fe]), out["t_heal"], out["t_heal_lower"],
                            out["t_heal_upper"])[0]
    record["t_heal_fe_rule"] = rule
    record["days"] = days.tolist()
    record["kc_fe_percent"] = kc_fe.tolist()
    return record


def _print_table(p: Prediction, days_given: bool, verify: dict[str, Any] | None) -> None:
    import numpy as np

    inside = "inside" if p.in_validity_range else "OUTSIDE"
    origin = p.model.get("id") or p.model.get("path")
    lines = [
        f"Model: {origin} ({p.model.get('source')}; trained on {p.model.get('n_training')} FE "
        f"runs, {p.model.get('created_utc')})",
        f"Scenario: bodyweight {p.bodyweight_g:g} g, Kax {p.kax_n_per_mm:g} N/mm, gap "
        f"{p.gap_mm:g} mm (IFM {p.ifm_mm:.3f} mm, IFS {p.ifs:.3f}) — {inside} the paper's "
        "validity range",
        f"Sigmoid Kc(t) = a / (1 + exp(-(t - t0)/b)): a = {p.a:.1f} ± {p.a_sd:.1f} % of intact, "
        f"b = {p.b:.2f} ± {p.b_sd:.2f} d, t0 = {p.t0:.2f} ± {p.t0_sd:.2f} d",
    ]
    search = f"{p.t_heal_search_days:g}"
    early = _fmt(p.t_heal_lower_days) if np.isfinite(p.t_heal_lower_days) else f"> {search}"
    late = _fmt(p.t_heal_upper_days) if np.isfinite(p.t_heal_upper_days) else f"> {search}"
    if np.isfinite(p.t_heal_days):
        lines.append(f"Time to heal (Kc ≥ 90 % of intact): {p.t_heal_days:.1f} days "
                     f"(95 % interval {early} – {late})")
    elif np.isfinite(p.t_heal_lower_days):
        lines.append(f"Time to heal: never on the mean curve (plateau a ≤ 90 % of intact); the "
                     f"band's upper edge reaches 90 % on day {p.t_heal_lower_days:.1f}")
    else:
        lines.append(f"Time to heal: never (plateau a ≤ 90 % of intact; the whole band stays "
                     f"below 90 % up to day {search})")
    f = p.fidelity
    lines.append(
        f"Fidelity vs the FE model ({f.get('basis')}): median max |ΔKc| "
        f"{_fmt(f.get('median_max_abs_error_percent'))} %, 90th percentile "
        f"{_fmt(f.get('p90_max_abs_error_percent'))} %, median |Δt_heal| "
        f"{_fmt(f.get('median_abs_t_heal_error_days'))} d, band coverage "
        f"{_fmt(100 * f['band_coverage'] if f.get('band_coverage') is not None else None)} %"
    )
    if verify is not None:
        lines.append(
            f"Verify (fresh FE run): max |ΔKc| {verify['max_abs_error_percent']:.2f} %, t_heal "
            f"FE {_fmt(verify['t_heal_fe_days'])} d vs surrogate "
            f"{_fmt(verify['t_heal_pred_days'])} d, {100 * verify['band_coverage']:.0f} % of "
            "FE points inside the band"
        )
    days = np.asarray(p.days)
    rows = np.arange(days.size)
    if not days_given:
        rows = rows[np.isclose(np.mod(days, TABLE_STEP_DAYS), 0)]
        lines.append(f"(every {TABLE_STEP_DAYS}th day shown; --days for others, --format json "
                     "for all)")
    lines.append(f"{'day':>6}  {'Kc mean %':>9}  {'95 % band':>17}")
    for i in rows:
        lines.append(f"{days[i]:>6g}  {p.kc_mean[i]:>9.1f}  "
                     f"[{p.kc_lower[i]:>6.1f}, {p.kc_upper[i]:>6.1f}]")
    typer.echo("\n".join(lines))


def write_prediction_csv(p: Prediction, stream: Any = None) -> None:
    """The ``--format csv`` rows of a one-scenario prediction, written to ``stream`` (stdout)."""
    import csv

    writer = csv.writer(sys.stdout if stream is None else stream, lineterminator="\n")
    writer.writerow(["bodyweight_g", "kax_n_per_mm", "gap_mm", "day", "kc_mean_percent",
                     "kc_lower_percent", "kc_upper_percent"])
    for d, m, lo, hi in zip(p.days, p.kc_mean, p.kc_lower, p.kc_upper, strict=True):
        writer.writerow([f"{p.bodyweight_g:g}", f"{p.kax_n_per_mm:g}", f"{p.gap_mm:g}",
                         f"{d:g}", f"{m:.4f}", f"{lo:.4f}", f"{hi:.4f}"])


def _plot(p: Prediction, path: Path, verify: dict[str, Any] | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.fill_between(p.days, p.kc_lower, p.kc_upper, alpha=0.3, label="95 % band")
    ax.plot(p.days, p.kc_mean, lw=2, label="surrogate mean")
    if verify is not None:
        ax.plot(verify["days"], verify["kc_fe_percent"], "k.", ms=3, label="FE (--verify)")
    ax.axhline(90.0, color="grey", ls="--", lw=1, label="90 % of intact (healed)")
    if np.isfinite(p.t_heal_days):
        ax.axvline(p.t_heal_days, color="grey", ls=":", lw=1)
    ax.set_xlabel("day")
    ax.set_ylabel("Kc (% of intact)")
    ax.set_title(f"BW {p.bodyweight_g:g} g, Kax {p.kax_n_per_mm:g} N/mm, gap {p.gap_mm:g} mm"
                 + ("" if p.in_validity_range else " (extrapolation)"), fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(path)
    except OSError as exc:
        from ratheal.fe_core.errors import RathealError

        raise RathealError(f"cannot write the plot {path}: {exc}") from exc
    finally:
        plt.close(fig)


@app.command("predict")
def predict_command(
    bodyweight: Annotated[
        str | None,
        typer.Option("--bodyweight", metavar="G", help="Bodyweight in grams (required)."),
    ] = None,
    kax: Annotated[
        str | None,
        typer.Option("--kax", metavar="N", help="Fixator axial stiffness in N/mm (required)."),
    ] = None,
    gap: Annotated[
        str | None, typer.Option("--gap", metavar="MM", help="Fracture gap in mm (required).")
    ] = None,
    days: Annotated[
        str | None,
        typer.Option("--days", metavar="DAYS",
                     help="Days of the curve: '0,7,14' or inclusive ranges '0:84:7' "
                          "(default: the simulated days 0..84)."),
    ] = None,
    output_format: Annotated[
        str, typer.Option("--format", metavar="table|json|csv", help="Output format.")
    ] = "table",
    plot: Annotated[
        Path | None, typer.Option("--plot", metavar="FILE.png", help="Also draw the curve.")
    ] = None,
    verify: Annotated[
        bool,
        typer.Option("--verify", help="Also run the FE model on this scenario (minutes) and "
                                      "print the deviation."),
    ] = False,
    model: Annotated[
        Path | None,
        typer.Option("--model", metavar="PATH",
                     help="Surrogate model file (stem, .npz or .json) instead of the store's "
                          "current model."),
    ] = None,
    model_dir: ModelDirOpt = None,
) -> None:
    """Kc(t) of a scenario from the surrogate, at once: mean, 95 % band, time to heal.

    The model is the model store's current one (see `ratheal models list`), else the shipped
    one; --model PATH picks a file. Outside the paper's validity range the answer is an
    extrapolation and says so (a warning on stderr, in_validity_range false).

    Example: ratheal predict --bodyweight 400 --kax 50 --gap 1 --format json
    """
    bw = required_positive("--bodyweight", bodyweight)
    k = required_positive("--kax", kax)
    g = required_positive("--gap", gap)
    if output_format not in FORMATS:
        raise _input_error(f"--format must be one of {', '.join(FORMATS)}, got {output_format!r}")
    day_list = parse_days(days) if days is not None else None

    from ratheal.surrogate.prediction import json_ready, predict

    surrogate, origin = _model_and_origin(model, model_dir)
    prediction = predict(bw, k, g, day_list, model=surrogate)
    prediction.model.update(origin)
    for warning in prediction.warnings:
        typer.echo(f"warning: {warning}", err=True)
    verified = _verify(prediction, surrogate) if verify else None
    if output_format == "json":
        data = prediction.to_dict()
        if verified is not None:
            data["verify"] = verified
        typer.echo(json.dumps(json_ready(data), allow_nan=False))
    elif output_format == "csv":
        write_prediction_csv(prediction)
    else:
        _print_table(prediction, day_list is not None, verified)
    if plot is not None:
        _plot(prediction, plot, verified)
        typer.echo(f"wrote {plot}", err=True)


@app.command("train")
def train_command(
    data: Annotated[
        list[Path] | None,
        typer.Option("--data", metavar="TABLE.parquet",
                     help="Training table, repeatable: the tables are trained on together "
                          "(default: the shipped training table and, if present, the shipped "
                          "table of active-learning runs)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", metavar="STEM",
                     help="Output stem: writes STEM.npz and STEM.json (default: the shipped "
                          "model's place, surrogate/models/surrogate)."),
    ] = None,
    validation: Annotated[
        Path | None,
        typer.Option("--validation", metavar="TABLE.parquet",
                     help="Held-out validation table whose fidelity figures are stored with "
                          "the model (default: the shipped validation table, if present)."),
    ] = None,
    no_validation: Annotated[
        bool, typer.Option("--no-validation", help="Do not validate, even if a table exists.")
    ] = False,
    kernel: Annotated[
        str, typer.Option("--kernel",
                          help="matern52, matern32, matern12, rbf, or 'auto': fit one model "
                               "with each and keep the lowest leave-one-out median max curve "
                               "error (never decided on the validation design).")
    ] = "auto",
    restarts: Annotated[
        int, typer.Option("--restarts", help="Optimiser restarts per GP.")
    ] = 5,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the optimiser restarts.")] = 0,
    curve_components: Annotated[
        int | None, typer.Option("--curve-components",
                                 help="Principal components of the curve model (default 5), "
                                      "kept when it beats the sigmoid of the parameter GPs on "
                                      "leave-one-out (0: never).")
    ] = None,
    output_format: Annotated[
        str, typer.Option("--format", metavar="table|json|csv", help="Output format.")
    ] = "table",
) -> None:
    """Fit the surrogate on a training table and write the model files (.npz + .json).

    The files are not put into the model store: `ratheal models add STEM --activate` does that
    (the nightly `ratheal retrain` trains, validates and promotes by itself).

    Example: ratheal train --data train.parquet --validation validation.parquet --out /tmp/m
    """
    from ratheal.surrogate.estimator import KERNELS
    from ratheal.surrogate.table import DEFAULT_VALIDATION_TABLE, default_training_tables
    from ratheal.surrogate.training import train

    if output_format not in FORMATS:
        raise _input_error(f"--format must be one of {', '.join(FORMATS)}, got {output_format!r}")
    if kernel != "auto" and kernel not in KERNELS:
        raise _input_error(f"--kernel must be auto or one of {', '.join(KERNELS)}, "
                           f"got {kernel!r}")
    kernels = list(KERNELS) if kernel == "auto" else [kernel]
    if restarts < 0:
        raise _input_error("--restarts must be ≥ 0")
    from ratheal.surrogate.curve_basis import DEFAULT_CURVE_COMPONENTS

    if curve_components is None:
        curve_components = DEFAULT_CURVE_COMPONENTS
    if curve_components < 0:
        raise _input_error("--curve-components must be ≥ 0")
    data = list(data) if data else default_training_tables()
    if no_validation:
        validation = None
    elif validation is None and DEFAULT_VALIDATION_TABLE.is_file():
        validation = DEFAULT_VALIDATION_TABLE
    model, (npz_path, json_path) = train(data, out, validation=validation, kernels=kernels,
                                         n_restarts_optimizer=restarts, random_state=seed,
                                         curve_components=curve_components)
    meta = model.metadata
    used = meta["training_data"]
    for name, info in meta["kernels"].items():
        for warning in info.get("fit_warnings", []):
            typer.echo(f"note ({name}): {warning.splitlines()[0]}", err=True)
    val = meta["metrics"]["validation"]
    if output_format != "table":
        _emit_train(output_format, meta, npz_path, json_path)
        return
    lines = [f"trained on {used['n_used']} of {used['n_rows']} runs of {used['source']} "
             f"(sha256 {used['sha256'][:12]}…; {used['n_failed']} failed, "
             f"{sum(used['dropped'].values())} dropped)"]
    for name, m in meta["metrics"]["loo"].items():
        line = (f"  LOO {name:>2}: Q² {m['q2']:.4f}, RMSE {m['rmse']:.3g} {m['unit']}"
                + (f", median |error| {m['median_abs_error']:.3g}"
                   if "median_abs_error" in m else ""))
        if m.get("q2_identified") is not None:
            line += (f"; over the {m['n_identified']} runs with t0 ≤ the last day: Q² "
                     f"{m['q2_identified']:.4f}, RMSE {m['rmse_identified']:.3g}")
        lines.append(line)
    selection = meta.get("kernel_selection")
    if selection:
        figures = ", ".join(f"{k} {v['median_max_abs_error_percent']:.2f} %"
                            for k, v in selection["candidates"].items())
        lines.append(f"  kernel {selection['chosen']}, chosen by LOO median max |ΔKc| "
                     f"({figures})")
    band = meta["band"]
    curve = band.get("curve_model") or {}
    if "selection" in curve:
        sel = curve["selection"]
        lines.append(f"  curve model ({curve['n_components']} components): {sel['chosen']} "
                     f"answers (LOO median max |ΔKc| curve {sel['loo_curve']:.2f} %, sigmoid "
                     f"{sel['loo_sigmoid']:.2f} %)")
    if model.curve is not None:
        lines.append(f"  band: inflation {curve['inflation']:.3f}, floor "
                     f"{curve['floor_sd_percent']:.3f} % (LOO coverage "
                     f"{100 * band['loo_coverage']:.1f} %)")
    else:
        lines.append(f"  band: inflation {band['inflation']:.3f}, floor "
                     f"{band['floor_sd_percent']:.3f} % (LOO coverage "
                     f"{100 * band['loo_coverage']:.1f} %)")
    lc = meta["metrics"]["loo_curves"]
    lines.append(f"  LOO curves: median max |ΔKc| {lc['median_max_abs_error_percent']:.2f} %, "
                 f"p90 {lc['p90_max_abs_error_percent']:.2f} %")
    if val is not None:
        s = val["summary"]
        lines.append(
            f"  validation ({s['n_scenarios']} runs): median max |ΔKc| "
            f"{s['median_max_abs_error_percent']:.2f} %, p90 {s['p90_max_abs_error_percent']:.2f}"
            f" %, median |Δt_heal| {_fmt(s['median_abs_t_heal_error_days'], '.2f')} d, "
            f"coverage {100 * s['band_coverage']:.1f} %; targets met: "
            f"{all(val['meets_targets'].values())}"
        )
    else:
        lines.append("  validation: none (run `ratheal validate --data TABLE --model "
                     f"{json_path.with_suffix('')} --store`)")
    lines.append(f"wrote {npz_path} and {json_path}")
    typer.echo("\n".join(lines))


def _emit_train(output_format: str, meta: dict[str, Any], npz_path: Path, json_path: Path) -> None:
    """``train --format json|csv``: what was fitted, with the figures of the table output."""
    from ratheal.cli.output import emit_json, emit_record_csv

    val = meta["metrics"]["validation"]
    record = {
        "model": {"npz": str(npz_path), "json": str(json_path)},
        "training_data": {k: v for k, v in meta["training_data"].items() if k != "provenance"},
        "loo": {name: {k: m[k] for k in ("q2", "rmse", "unit")}
                for name, m in meta["metrics"]["loo"].items()},
        "loo_curves": meta["metrics"]["loo_curves"],
        "kernel": meta["settings"].get("kernel"),
        "kernel_selection": meta.get("kernel_selection"),
        "band": {k: meta["band"][k] for k in ("inflation", "floor_sd_percent", "loo_coverage")},
        "validation": None if val is None else val["summary"],
        "meets_targets": None if val is None else val["meets_targets"],
    }
    if output_format == "json":
        emit_json(record)
    else:
        emit_record_csv(record)


def _print_validation_table(result: dict[str, Any], origin: str) -> None:
    s = result["summary"]
    targets = result["targets"]
    ok = result["meets_targets"]
    lo, hi = targets["band_coverage"]

    def mark(key: str) -> str:
        return "meets" if ok[key] else "MISSES"

    lines = [
        f"model {origin}: validated on {s['n_scenarios']} FE runs of {result['table']['source']}",
        f"  median max |ΔKc|   {_fmt(s['median_max_abs_error_percent'], '.2f'):>7} %  "
        f"target ≤ {targets['median_max_abs_error_percent']:g} %   "
        f"{mark('median_max_abs_error_percent')}",
        f"  p90 max |ΔKc|      {_fmt(s['p90_max_abs_error_percent'], '.2f'):>7} %  "
        f"target ≤ {targets['p90_max_abs_error_percent']:g} %   "
        f"{mark('p90_max_abs_error_percent')}",
        f"  median |Δt_heal|   {_fmt(s['median_abs_t_heal_error_days'], '.2f'):>7} d  "
        f"target ≤ {targets['median_abs_t_heal_error_days']:g} d   "
        f"{mark('median_abs_t_heal_error_days')}",
        f"  band coverage      {_fmt(100 * s['band_coverage'], '.1f'):>7} %  "
        f"target {100 * lo:g}–{100 * hi:g} %  {mark('band_coverage')}",
        f"  heal mismatches    {s['heal_mismatch_count']:>7d}",
        f"  worst run: max |ΔKc| {_fmt(s['max_max_abs_error_percent'], '.2f')} % "
        "(--format csv or json for every run)",
    ]
    typer.echo("\n".join(lines))


@app.command("validate")
def validate_command(
    data: Annotated[
        Path | None,
        typer.Option("--data", metavar="TABLE.parquet",
                     help="Validation table of fresh FE runs (default: the shipped one)."),
    ] = None,
    model: Annotated[
        Path | None,
        typer.Option("--model", metavar="PATH",
                     help="Surrogate model file (default: the store's current model, else the "
                          "shipped one)."),
    ] = None,
    model_dir: ModelDirOpt = None,
    store: Annotated[
        bool, typer.Option("--store", help="Store the figures in the model's .json file.")
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", metavar="FILE.json",
                     help="Also write the JSON document (as --format json prints it) here."),
    ] = None,
    check: Annotated[
        bool, typer.Option("--check", help="Exit with code 1 if a target of issue 5 is missed.")
    ] = False,
    output_format: Annotated[
        str, typer.Option("--format", metavar="table|json|csv",
                          help="Output format: table (summary), json (everything), csv (one "
                               "row per validation run).")
    ] = "table",
) -> None:
    """Fidelity of the surrogate against fresh FE runs it was not trained on.

    Figures: median and 90th percentile of the max |ΔKc| per run, median |Δt_heal|, share of
    FE points inside the 95 % band, heal mismatches, against the targets of docs/SURROGATE.md.

    Example: ratheal validate --data validation.parquet --format json --check
    """
    from ratheal.fe_core.errors import RathealError
    from ratheal.surrogate.artifact import store_validation
    from ratheal.surrogate.fidelity import validate
    from ratheal.surrogate.prediction import json_ready
    from ratheal.surrogate.table import DEFAULT_VALIDATION_TABLE

    if output_format not in FORMATS:
        raise _input_error(f"--format must be one of {', '.join(FORMATS)}, got {output_format!r}")
    surrogate, origin = _model_and_origin(model, model_dir)
    if store and origin["source"] == "store":
        raise _input_error("--store does not modify models of the model store (they never "
                           "change once published); validate a model file with --model PATH")
    result = json_ready(validate(surrogate, data if data is not None else DEFAULT_VALIDATION_TABLE))
    text = json.dumps({**result, "model": {"path": surrogate.path, **origin}}, indent=1,
                      allow_nan=False)
    if output_format == "json":
        typer.echo(text)
    elif output_format == "csv":
        from ratheal.cli.output import emit_csv

        header = ["run_key", "bodyweight_g", "kax_n_per_mm", "gap_mm", "max_abs_error_percent",
                  "t_heal_fe_days", "t_heal_pred_days", "t_heal_error_days", "heal_agrees",
                  "band_coverage", "t_heal_in_interval", "n_points"]
        emit_csv(header, [[r.get(k) for k in header] for r in result["scenarios"]])
    else:
        _print_validation_table(result, origin["id"] or str(surrogate.path))
    if out is not None:
        out.write_text(text + "\n")
    if store:
        path = store_validation(surrogate.path, result)
        typer.echo(f"stored the validation figures in {path}", err=True)
    if check and not all(result["meets_targets"].values()):
        missed = [k for k, ok in result["meets_targets"].items() if not ok]
        raise RathealError(f"validation misses the target(s) {', '.join(missed)}")
