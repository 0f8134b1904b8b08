"""``ratheal train``: fit the surrogate on training tables and write the model files."""

from pathlib import Path
from typing import Annotated, Any

import typer

from ratheal.cli.app import app
from ratheal.cli.options import (
    FormatOpt,
    KernelChoice,
    TrainingTablesOpt,
    ValidationTableOpt,
    choice_option,
    choice_values,
)
from ratheal.cli.output import emit_json, emit_record_csv, emit_text, fmt, note

__all__ = ["train_command", "train_record", "train_lines"]


def train_record(meta: dict[str, Any], npz_path: Path, json_path: Path) -> dict[str, Any]:
    """``train --format json|csv``: what was fitted, with the figures of the table output."""
    val = meta["metrics"]["validation"]
    return {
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


def _loo_lines(meta: dict[str, Any]) -> list[str]:
    """Leave-one-out figures of each output GP and of the kernel choice."""
    lines = []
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
    return lines


def _band_lines(meta: dict[str, Any], has_curve_model: bool) -> list[str]:
    """The curve model's choice and the band's calibration."""
    band = meta["band"]
    curve = band.get("curve_model") or {}
    lines = []
    if "selection" in curve:
        sel = curve["selection"]
        lines.append(f"  curve model ({curve['n_components']} components): {sel['chosen']} "
                     f"answers (LOO median max |ΔKc| curve {sel['loo_curve']:.2f} %, sigmoid "
                     f"{sel['loo_sigmoid']:.2f} %)")
    source = curve if has_curve_model else band
    lines.append(f"  band: inflation {source['inflation']:.3f}, floor "
                 f"{source['floor_sd_percent']:.3f} % (LOO coverage "
                 f"{100 * band['loo_coverage']:.1f} %)")
    lc = meta["metrics"]["loo_curves"]
    lines.append(f"  LOO curves: median max |ΔKc| {lc['median_max_abs_error_percent']:.2f} %, "
                 f"p90 {lc['p90_max_abs_error_percent']:.2f} %")
    return lines


def train_lines(meta: dict[str, Any], has_curve_model: bool, npz_path: Path,
                json_path: Path) -> list[str]:
    """The table output: data used, leave-one-out figures, band, validation, files."""
    used = meta["training_data"]
    lines = [f"trained on {used['n_used']} of {used['n_rows']} runs of {used['source']} "
             f"(sha256 {used['sha256'][:12]}…; {used['n_failed']} failed, "
             f"{sum(used['dropped'].values())} dropped)"]
    lines += _loo_lines(meta) + _band_lines(meta, has_curve_model)
    val = meta["metrics"]["validation"]
    if val is not None:
        s = val["summary"]
        lines.append(
            f"  validation ({s['n_scenarios']} runs): median max |ΔKc| "
            f"{s['median_max_abs_error_percent']:.2f} %, p90 {s['p90_max_abs_error_percent']:.2f}"
            f" %, median |Δt_heal| {fmt(s['median_abs_t_heal_error_days'], '.2f')} d, "
            f"coverage {100 * s['band_coverage']:.1f} %; targets met: "
            f"{all(val['meets_targets'].values())}")
    else:
        lines.append("  validation: none (run `ratheal validate --data TABLE --model "
                     f"{json_path.with_suffix('')} --store`)")
    lines.append(f"wrote {npz_path} and {json_path}")
    return lines


@app.command("train")
def train_command(
    data: TrainingTablesOpt = None,
    out: Annotated[Path | None, typer.Option(
        "--out", metavar="STEM",
        help="Output stem: writes STEM.npz and STEM.json (default: the shipped "
             "model's place, surrogate/models/surrogate).")] = None,
    validation: ValidationTableOpt = None,
    no_validation: Annotated[bool, typer.Option(
        "--no-validation", help="Do not validate, even if a table exists.")] = False,
    kernel: Annotated[KernelChoice, choice_option(
        "--kernel", KernelChoice,
        "GP kernel, or auto: fit one model with each and keep the lowest "
        "leave-one-out median max curve error (never decided on the validation "
        "design).", noun="kernel", special=("auto",))] = "auto",
    restarts: Annotated[int, typer.Option("--restarts", help="Optimiser restarts per GP.")] = 5,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the optimiser restarts.")] = 0,
    curve_components: Annotated[int | None, typer.Option(
        "--curve-components",
        help="Principal components of the curve model (default 5), kept when it "
             "beats the sigmoid of the parameter GPs on leave-one-out (0: never).")] = None,
    output_format: FormatOpt = "table",
) -> None:
    """Fit the surrogate on a training table and write the model files (.npz + .json).

    The files are not put into the model store: `ratheal models add STEM --activate` does that
    (the nightly `ratheal retrain` trains, validates and promotes by itself).

    Example: ratheal train --data train.parquet --validation validation.parquet --out /tmp/m
    """
    from ratheal.fe_core.errors import InputError
    from ratheal.surrogate.curve_basis import DEFAULT_CURVE_COMPONENTS
    from ratheal.surrogate.table import DEFAULT_VALIDATION_TABLE, default_training_tables
    from ratheal.surrogate.training import train

    kernels = [k for k in choice_values(KernelChoice) if k != "auto"] if kernel == "auto" \
        else [kernel]
    components = DEFAULT_CURVE_COMPONENTS if curve_components is None else curve_components
    for option, value in (("--restarts", restarts), ("--curve-components", components)):
        if value < 0:
            raise InputError(f"{option} must be ≥ 0")
    if no_validation:
        validation = None
    elif validation is None and DEFAULT_VALIDATION_TABLE.is_file():
        validation = DEFAULT_VALIDATION_TABLE
    model, (npz_path, json_path) = train(
        list(data) if data else default_training_tables(), out, validation=validation,
        kernels=kernels, n_restarts_optimizer=restarts, random_state=seed,
        curve_components=components)
    meta = model.metadata
    for name, info in meta["kernels"].items():
        for warning in info.get("fit_warnings", []):
            note(f"note ({name}): {warning.splitlines()[0]}")
    if output_format == "json":
        emit_json(train_record(meta, npz_path, json_path))
    elif output_format == "csv":
        emit_record_csv(train_record(meta, npz_path, json_path))
    else:
        emit_text(train_lines(meta, model.curve is not None, npz_path, json_path))
