"""``ratheal sensitivity``, ``ratheal compare`` and ``ratheal heal-map``: the surrogate's analyses.

All three answer from the surrogate (``--model``, default the shipped model), print a table,
JSON or CSV (``--format``) and draw a figure with ``--plot`` (docs/SURROGATE.md §11). Inputs are
taken as text and validated here, so every bad value gives one ``error:`` line and exit code 2.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from ratheal.cli.app import app
from ratheal.cli.predict_cmd import _input_error

__all__ = ["sensitivity_command", "compare_command", "heal_map_command", "FORMATS"]

#: Output formats of the three commands.
FORMATS = ("table", "json", "csv")
#: Rows of the sensitivity table when no --days are given (weekly).
TABLE_STEP_DAYS = 7

FormatOpt = Annotated[str, typer.Option("--format", metavar="table|json|csv",
                                        help="Output format.")]
PlotOpt = Annotated[Path | None, typer.Option("--plot", metavar="FILE.png",
                                              help="Also draw the figure (.png, .pdf, .svg).")]
ModelOpt = Annotated[Path | None, typer.Option(
    "--model", metavar="PATH",
    help="Surrogate model file (stem, .npz or .json) instead of the store's current model.")]
ModelDirOpt = Annotated[Path | None, typer.Option(
    "--model-dir", metavar="DIR",
    help="Model store whose current model answers (default: $RATHEAL_HOME, else "
         "$XDG_DATA_HOME/ratheal, else ~/.local/share/ratheal; the shipped model if the store "
         "has none).")]


def _surrogate(model: Path | None, model_dir: Path | None) -> tuple[Any, dict[str, Any]]:
    """The surrogate that answers and where it came from, exactly as ``ratheal predict``."""
    from ratheal.cli.predict_cmd import _model_and_origin

    return _model_and_origin(model, model_dir)


def _number(option: str, value: str | None, *, positive: bool = False,
            default: float | None = None) -> float:
    from ratheal.fe_core.errors import require_finite, require_positive

    if value is None:
        if default is None:
            raise _input_error(f"{option} is required")
        return default
    if positive:
        return require_positive(option, value)
    number = require_finite(option, value)
    if number < 0:
        raise _input_error(f"{option} must be >= 0, got {value!r}")
    return number


def _check(output_format: str, plot: Path | None) -> None:
    if output_format not in FORMATS:
        raise _input_error(f"--format must be one of {', '.join(FORMATS)}, got "
                           f"{output_format!r}")
    if plot is not None:
        from ratheal.surrogate.analysis_plots import check_plot_path

        check_plot_path(plot)


def _fmt(value: Any, spec: str = ".1f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def _model_line(info: dict[str, Any]) -> str:
    """``Model: <id or path> (<source>; trained on N FE runs, <date>)``, as ``ratheal predict``."""
    origin = info.get("id") or info.get("path")
    return (f"Model: {origin} ({info.get('source')}; trained on {info.get('n_training')} FE runs, "
            f"{info.get('created_utc')})")


def _warn(messages: list[str]) -> None:
    for message in messages:
        typer.echo(f"warning: {message}", err=True)


def _json(data: Any) -> None:
    from ratheal.surrogate.prediction import json_ready

    typer.echo(json.dumps(json_ready(data), allow_nan=False))


def _csv(rows: list[list[Any]]) -> None:
    writer = csv.writer(sys.stdout, lineterminator="\n")
    writer.writerows([[_fmt(v, ".4f") if isinstance(v, float) else v for v in row]
                      for row in rows])


# --- sensitivity -----------------------------------------------------------------------------

def _sensitivity_table(r: Any, days_given: bool) -> str:
    import numpy as np

    lines = [
        _model_line(r.model),
        f"Scenario: bodyweight {r.bodyweight_g:g} ± {r.sd_bodyweight_g:g} g, Kax "
        f"{r.kax_n_per_mm:g} N/mm (pin offset {r.offset_mm:.2f} ± {r.sd_offset_mm:g} mm, beam "
        f"theory; Kax ∝ offset^{r.kax_log_slope:.2f} → sampled Kax SD {r.kax_samples_sd:.1f} "
        f"N/mm, 95 % {r.kax_samples_p2_5:.1f}–{r.kax_samples_p97_5:.1f}), gap {r.gap_mm:g} ± "
        f"{r.sd_gap_mm:g} mm; {r.samples} samples, seed {r.seed}",
        f"Kc: largest SD {r.max_kc_sd:.1f} % of intact (day {r.max_kc_sd_day:g}), largest range "
        f"(max − min) {r.max_kc_range:.1f} %",
    ]
    if math.isfinite(r.t_heal_mean):
        lines.append(f"Time to heal: nominal {_fmt(r.t_heal_nominal)} d; samples mean "
                     f"{r.t_heal_mean:.1f} d, SD {r.t_heal_sd:.2f} d, range {r.t_heal_min:.1f}–"
                     f"{r.t_heal_max:.1f} d; {100 * r.t_heal_never_fraction:.1f} % never heal")
    else:
        lines.append("Time to heal: no sample reaches 90 % of intact")
    if r.by_input:
        parts = [f"{name} alone: SD ≤ {v['max_kc_sd']:.1f} %, t_heal SD "
                 f"{_fmt(v['t_heal_sd'], '.2f')} d" for name, v in r.by_input.items()]
        lines.append("One input at a time: " + "; ".join(parts))
    days = np.asarray(r.days)
    rows = np.arange(days.size)
    if not days_given:
        rows = rows[np.isclose(np.mod(days, TABLE_STEP_DAYS), 0)]
        lines.append(f"(every {TABLE_STEP_DAYS}th day shown; --days for others, --format json "
                     "for all)")
    lines.append(f"{'day':>6}  {'nominal':>7}  {'mean':>6}  {'SD':>5}  {'min':>6}  {'max':>6}  "
                 f"{'range':>6}  {'2.5–97.5 %':>15}")
    for i in rows:
        lines.append(f"{days[i]:>6g}  {r.kc_nominal[i]:>7.1f}  {r.kc_mean[i]:>6.1f}  "
                     f"{r.kc_sd[i]:>5.1f}  {r.kc_min[i]:>6.1f}  {r.kc_max[i]:>6.1f}  "
                     f"{r.kc_range[i]:>6.1f}  [{r.kc_p2_5[i]:>5.1f}, {r.kc_p97_5[i]:>5.1f}]")
    return "\n".join(lines)


@app.command("sensitivity")
def sensitivity_command(
    bodyweight: Annotated[str | None, typer.Option("--bodyweight", metavar="G",
                                                   help="Nominal bodyweight in g (required).")
                          ] = None,
    kax: Annotated[str | None, typer.Option("--kax", metavar="N",
                                            help="Nominal fixator Kax in N/mm (required).")
                   ] = None,
    gap: Annotated[str | None, typer.Option("--gap", metavar="MM",
                                            help="Nominal gap in mm (required).")] = None,
    sd_bodyweight: Annotated[str | None, typer.Option(
        "--sd-bodyweight", metavar="G", help="SD of the bodyweight (default 25 g, the paper's)."
    )] = None,
    sd_gap: Annotated[str | None, typer.Option(
        "--sd-gap", metavar="MM", help="SD of the gap (default 0.1 mm, the paper's).")] = None,
    sd_offset: Annotated[str | None, typer.Option(
        "--sd-offset", metavar="MM",
        help="SD of the pin offset (default 0.5 mm, the paper's); mapped to Kax scatter.")
    ] = None,
    samples: Annotated[int, typer.Option("--samples", metavar="N",
                                         help="Monte Carlo samples.")] = 2000,
    seed: Annotated[int, typer.Option("--seed", help="Random seed.")] = 0,
    days: Annotated[str | None, typer.Option(
        "--days", metavar="DAYS", help="Days: '0,7,14' or ranges '0:84:7' (default 0..84).")
    ] = None,
    output_format: FormatOpt = "table",
    plot: PlotOpt = None,
    model: ModelOpt = None,
    model_dir: ModelDirOpt = None,
) -> None:
    """Scatter of Kc(t) and t_heal from scatter of bodyweight, gap and pin offset (Monte Carlo).

    Example: ratheal sensitivity --bodyweight 400 --kax 102 --gap 1 --plot rigid.png
    """
    from ratheal.cli.predict_cmd import parse_days
    from ratheal.surrogate.sensitivity import PAPER_INPUT_SDS, sensitivity

    bw = _number("--bodyweight", bodyweight, positive=True)
    k = _number("--kax", kax, positive=True)
    g = _number("--gap", gap, positive=True)
    sds = [_number(opt, value, default=PAPER_INPUT_SDS[name]) for opt, value, name in (
        ("--sd-bodyweight", sd_bodyweight, "bodyweight_g"), ("--sd-gap", sd_gap, "gap_mm"),
        ("--sd-offset", sd_offset, "offset_mm"))]
    if samples < 2:
        raise _input_error(f"--samples must be >= 2, got {samples}")
    _check(output_format, plot)
    day_list = parse_days(days) if days is not None else None
    surrogate, origin = _surrogate(model, model_dir)
    result = sensitivity(bw, k, g, *sds, samples=samples, seed=seed, days=day_list,
                         model=surrogate)
    result.model.update(origin)
    _warn(result.warnings)
    if output_format == "json":
        _json(result.to_dict())
    elif output_format == "csv":
        rows: list[list[Any]] = [["day", "kc_nominal", "kc_mean", "kc_sd", "kc_min", "kc_max",
                                  "kc_range", "kc_p2_5", "kc_p97_5"]]
        for i, day in enumerate(result.days):
            rows.append([f"{day:g}", *(float(getattr(result, name)[i]) for name in rows[0][1:])])
        _csv(rows)
    else:
        typer.echo(_sensitivity_table(result, day_list is not None))
    if plot is not None:
        from ratheal.surrogate.analysis_plots import plot_sensitivity

        typer.echo(f"wrote {plot_sensitivity(result, plot)}", err=True)


# --- compare ---------------------------------------------------------------------------------

def _vivo(row: Any) -> str:
    s = row.study
    if s.statistic == "mean_sd":
        return f"{s.center:g} ± {s.spread:g}"
    return f"{s.center:g} [{s.low:g}–{s.high:g}]"


def _compare_table(result: Any) -> str:
    counts = result.counts()
    header = (f"{'row':>3}  {'study':<34} {'day':>4} {'BW g':>5} {'Kax':>6} {'gap':>4}  "
              f"{'ex vivo %':>13}  {'model % [95 % band]':>21}  {'Δ':>6}  {'paper':>5}  verdict")
    lines = [_model_line(result.model), header]
    for r in result.rows:
        s = r.study
        flag = "" if r.in_validity_range else " (extrapolation)"
        lines.append(
            f"{s.data_row:>3}  {s.study[:34]:<34} {s.day:>4g} {s.bodyweight_g:>5g} "
            f"{s.kax_n_per_mm:>6g} {s.gap_mm:>4g}  {_vivo(r):>13}  "
            f"{r.kc_model:>6.1f} [{r.kc_model_lower:>5.1f}, {r.kc_model_upper:>5.1f}]  "
            f"{r.difference:>+6.1f}  {_fmt(s.kc_sim_paper, '.0f'):>5}  {r.verdict}{flag}")
    lines.append(
        f"{len(result.rows)} rows: {counts['agree']} agree (model within 1 SD / the IQR), "
        f"{counts['agree within scatter']} agree within scatter (intervals overlap with the "
        f"model band ± {result.scatter_percent:g} %), {counts['mismatch']} mismatch. "
        "Δ = model − ex vivo (% of intact); paper = the paper's simulated Kc where given.")
    notes = [(r.study.data_row, r.study.note) for r in result.rows if r.study.note]
    for row, note in notes:
        lines.append(f"  row {row}: {note}")
    return "\n".join(lines)


@app.command("compare")
def compare_command(
    studies: Annotated[Path | None, typer.Option(
        "--studies", metavar="FILE.csv",
        help="Published in vivo results (required; see docs/SURROGATE.md §11), e.g. "
             "examples/studies.csv.")] = None,
    scatter: Annotated[str | None, typer.Option(
        "--scatter", metavar="PERCENT",
        help="Half-width added to the model band in the verdict (default 14, the paper's "
             "Fig. 5).")] = None,
    output_format: FormatOpt = "table",
    plot: PlotOpt = None,
    model: ModelOpt = None,
    model_dir: ModelDirOpt = None,
) -> None:
    """Published in vivo Kc beside the mechanically expected Kc: difference and verdict.

    Example: ratheal compare --studies examples/studies.csv --plot fig5.png
    """
    from ratheal.surrogate.compare import PAPER_SCATTER_PERCENT, compare_studies, read_studies

    if studies is None:
        raise _input_error("--studies is required")
    allowance = _number("--scatter", scatter, default=PAPER_SCATTER_PERCENT)
    _check(output_format, plot)
    rows = read_studies(studies)
    surrogate, origin = _surrogate(model, model_dir)
    result = compare_studies(rows, model=surrogate, scatter_percent=allowance)
    result.model.update(origin)
    _warn(result.warnings)
    if output_format == "json":
        _json({"scatter_percent": result.scatter_percent, "counts": result.counts(),
               "rows": [r.to_dict() for r in result.rows], "warnings": result.warnings,
               "model": result.model})
    elif output_format == "csv":
        data = [r.to_dict() for r in result.rows]
        _csv([list(data[0])] + [list(d.values()) for d in data])
    else:
        typer.echo(_compare_table(result))
    if plot is not None:
        from ratheal.surrogate.analysis_plots import plot_comparison

        typer.echo(f"wrote {plot_comparison(result, plot)}", err=True)


# --- heal-map --------------------------------------------------------------------------------

def _parse_gaps(text: str) -> list[float]:
    from ratheal.fe_core.errors import require_positive

    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise _input_error("--gaps: no gap given")
    return [require_positive("--gaps", p) for p in parts]


@app.command("heal-map")
def heal_map_command(
    gaps: Annotated[str, typer.Option("--gaps", metavar="MM,MM",
                                      help="Gaps, comma-separated (default 1,2 as Fig. 6).")
                    ] = "1,2",
    output_format: FormatOpt = "table",
    plot: PlotOpt = None,
    model: ModelOpt = None,
    model_dir: ModelDirOpt = None,
) -> None:
    """Time to heal over bodyweight × Kax for given gaps, from the surrogate (the paper's Fig. 6).

    Example: ratheal heal-map --gaps 1,2 --plot fig6.png
    """
    from ratheal.surrogate.heal_map import heal_map

    gap_list = _parse_gaps(gaps)
    _check(output_format, plot)
    surrogate, origin = _surrogate(model, model_dir)
    result = heal_map(gap_list, model=surrogate)
    result.model.update(origin)
    _warn(result.warnings)
    if output_format == "json":
        _json({"simulated_days": result.simulated_days,
               "panels": [p.to_dict() for p in result.table], "warnings": result.warnings,
               "model": result.model})
    elif output_format == "csv":
        rows: list[list[Any]] = [["gap_mm", "bodyweight_g", "kax_n_per_mm", "t_heal_days",
                                  "t_heal_lower_days", "t_heal_upper_days"]]
        for p in result.table:
            for i, bw in enumerate(p.bodyweights_g):
                for j, k in enumerate(p.kax_n_per_mm):
                    rows.append([f"{p.gap_mm:g}", f"{bw:g}", f"{k:g}", float(p.t_heal[i, j]),
                                 float(p.t_heal_lower[i, j]), float(p.t_heal_upper[i, j])])
        _csv(rows)
    else:
        lines = [_model_line(result.model)]
        for p in result.table:
            lines.append(f"time to heal (days; Kc reaches 90 % of intact), gap {p.gap_mm:g} mm "
                         "(rows BW in g, columns Kax in N/mm; 'never': plateau ≤ 90 %):")
            lines.append(f"{'BW':>6} " + " ".join(f"{k:>7g}" for k in p.kax_n_per_mm))
            for i, bw in enumerate(p.bodyweights_g):
                cells = ["never" if not math.isfinite(v) else f"{v:.1f}" for v in p.t_heal[i]]
                lines.append(f"{bw:>6g} " + " ".join(f"{c:>7}" for c in cells))
            lines.append("")
        lines.append(f"(simulated days: {result.simulated_days:g}; later values are the "
                     "sigmoid's extrapolation)")
        typer.echo("\n".join(lines))
    if plot is not None:
        from ratheal.surrogate.analysis_plots import plot_heal_map

        typer.echo(f"wrote {plot_heal_map(result, plot)}", err=True)
