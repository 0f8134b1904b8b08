"""``ratheal calibrate``: Latin-hypercube calibration of the four rat thresholds.

See docs/CALIBRATION.md §5–§8.

Heavy libraries are imported inside the command so that ``ratheal --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from ratheal.cli.app import app

if TYPE_CHECKING:  # pragma: no cover
    from ratheal.fe_core.settings import ModelSettings
    from ratheal.training_data.calibration import CalibrationResult
    from ratheal.training_data.targets import TargetSet

__all__ = ["calibrate_command"]

#: Mesh resolutions accepted by --resolution when the FE core does not list its own.
_RESOLUTIONS = ("coarse", "default", "fine", "finer")


def _base_settings(resolution: str, days: int | None, last_day: int) -> ModelSettings:
    from ratheal.fe_core import settings as fe_settings
    from ratheal.fe_core.errors import InputError

    known = tuple(getattr(fe_settings, "RESOLUTIONS", _RESOLUTIONS))
    if resolution not in known:
        raise InputError(f"--resolution must be one of {', '.join(known)}, got {resolution!r}")
    horizon = last_day if days is None else days
    if days is not None and days < max(1, last_day):
        raise InputError(f"--days {days} ends before the last target day {last_day}")
    return fe_settings.ModelSettings().replace(
        mesh=fe_settings.MeshSettings(resolution=resolution), days=max(1, horizon))


def _fmt(value: float | None, spec: str = ".2f") -> str:
    import math

    return "–" if value is None or not math.isfinite(value) else format(value, spec)


@app.command("calibrate")
def calibrate_command(
    targets: Annotated[
        Path | None,
        typer.Option("--targets", metavar="FILE.csv",
                     help="Targets CSV: bodyweight_g,kax_n_per_mm,gap_mm,day,kc_mean[,kc_sd] "
                          "(required; see docs/CALIBRATION.md §5)."),
    ] = None,
    designs: Annotated[
        int, typer.Option("--designs", metavar="N",
                          help="Threshold designs in the Latin hypercube (the paper used 600).")
    ] = 600,
    designs_from: Annotated[
        Path | None,
        typer.Option("--designs-from", metavar="FILE.csv",
                     help="Run the designs of an earlier calibration's ranking.csv (best "
                          "first; at most --designs of them) or designs.csv instead of a "
                          "hypercube, e.g. to confirm the best ones at a finer mesh."),
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option("--jobs", "-j", help="Worker processes (default: the number of cores)."),
    ] = None,
    backend: Annotated[
        str, typer.Option("--backend", help="'loky' (local processes) or 'dask'.")
    ] = "loky",
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Dask scheduler address (with --backend dask)."),
    ] = None,
    resolution: Annotated[
        str, typer.Option("--resolution", help="Mesh resolution: coarse, default, fine or finer.")
    ] = "default",
    days: Annotated[
        int | None,
        typer.Option("--days", help="Simulated days (default: the last target day)."),
    ] = None,
    ranges: Annotated[
        list[str] | None,
        typer.Option("--ranges", metavar="NAME=LOW:HIGH",
                     help="Search range of a threshold in % of strain, e.g. "
                          "'ev_cart_high=-2:-0.5' or 'ed_cart_high=23' (fixed); comma-separated "
                          "or repeated. Defaults bracket the paper's and the sheep values."),
    ] = None,
    vary: Annotated[
        list[str] | None,
        typer.Option("--vary", metavar="SECTION.FIELD=LOW:HIGH",
                     help="Another calibration variable and its range, in the setting's own "
                          "units, e.g. 'load.moment_x_bw_mm=25:40', "
                          "'rules.rate_ramp_fraction=0.1:0.4', "
                          "'materials.healing_connective.youngs_modulus_mpa=0.01:0.1'; "
                          "repeatable."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", metavar="SECTION.FIELD=VALUE",
                     help="Change a setting of the base model, e.g. "
                          "'rules.rate_scaling=proportional'; repeatable."),
    ] = None,
    rounds: Annotated[
        int, typer.Option("--rounds", metavar="N",
                          help="Emulator rounds after the hypercube: a GP of the score places "
                               "--per-round new designs each round (0: hypercube only).")
    ] = 0,
    per_round: Annotated[
        int, typer.Option("--per-round", metavar="N", help="Designs placed per emulator round.")
    ] = 4,
    acquisition: Annotated[
        str, typer.Option("--acquisition", metavar="ei|mean",
                          help="Where the emulator places designs: expected improvement (ei) "
                               "or the lowest emulated score (mean).")
    ] = "ei",
    store: Annotated[
        Path | None,
        typer.Option("--store", help="Run store folder (default $RATHEAL_CALIBRATION_STORE or "
                                     "./calibration_store)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", metavar="DIR",
                     help="Folder for ranking.csv, best.json, designs.csv (default "
                          "STORE/calibration/<tag>)."),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of the hypercube.")] = None,
    top: Annotated[int, typer.Option("--top", help="Designs shown in the ranking (table and "
                                                   "json).")] = 10,
    output_format: Annotated[
        str, typer.Option("--format", metavar="table|json|csv",
                          help="Output format (csv: the whole ranking, as ranking.csv).")
    ] = "table",
    retry_failed: Annotated[
        bool, typer.Option("--retry-failed", help="Run again the runs stored as failed.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    simulator: Annotated[
        str | None,
        typer.Option("--simulator", hidden=True,
                     help="Testing only: dotted name of a simulator instead of the FE model."),
    ] = None,
) -> None:
    """Calibrate the model against target Kc values: Latin hypercube (and emulator rounds),
    FE runs, ranking by target fit.

    The variables are the four rat thresholds (--ranges) and any other numeric setting
    (--vary); targets are a mean ± SD or a band with optional gap tissue criteria. Every
    design × target scenario is one FE run, stored at once: rerun the same command to resume.
    Writes ranking.csv, best.json and designs.csv.

    Exit code 1 if a run failed (the files are still written).

    Example: ratheal calibrate --targets examples/calibration_targets.csv --designs 600 -j 2

    Example: ratheal calibrate --targets examples/calibration_targets_paper.csv
    --set rules.rate_scaling=proportional --vary load.moment_x_bw_mm=28:38 --designs 24
    --rounds 3 --per-round=4 --resolution coarse -j 2
    """
    from joblib import cpu_count

    from ratheal.fe_core.errors import InputError, RathealError
    from ratheal.training_data.calibration import DEFAULT_SEED, parse_ranges, run_calibration
    from ratheal.training_data.calibration_variables import (
        parse_assignments,
        parse_variable_ranges,
        with_settings,
    )
    from ratheal.training_data.simulators import DEFAULT_SIMULATOR
    from ratheal.training_data.targets import read_targets

    if targets is None:
        raise InputError("--targets is required")
    if output_format not in ("table", "json", "csv"):
        raise InputError(f"--format must be one of table, json, csv, got {output_format!r}")
    if top < 0:
        raise InputError(f"--top must be >= 0, got {top}")
    if designs < 1:
        raise InputError(f"--designs must be >= 1, got {designs}")
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    if backend not in ("loky", "dask"):
        raise InputError(f"--backend must be loky or dask, got {backend!r}")
    if scheduler is not None and backend != "dask":
        raise InputError("--scheduler needs --backend dask")
    if rounds < 0 or per_round < 1:
        raise InputError("--rounds must be >= 0 and --per-round >= 1")
    if acquisition not in ("ei", "mean"):
        raise InputError(f"--acquisition must be ei or mean, got {acquisition!r}")
    target_set = read_targets(targets)
    settings = _base_settings(resolution, days, target_set.last_day)
    settings = with_settings(settings, parse_assignments(settings, set_ or []))
    bounds = {**parse_ranges(ranges), **parse_variable_ranges(settings, vary or [])}
    options = dict(
        settings=settings, store_dir=store, out_dir=out,
        jobs=jobs if jobs is not None else cpu_count(), backend=backend, scheduler=scheduler,
        simulator=simulator or DEFAULT_SIMULATOR, retry_failed=retry_failed,
        progress=not quiet)
    chosen_seed = DEFAULT_SEED if seed is None else seed
    if designs_from is not None:
        from ratheal.training_data.calibration_output import read_designs

        if rounds:
            raise InputError("--designs-from runs the given designs: it takes no --rounds")
        chosen = read_designs(designs_from, designs)
        for name in chosen[0]:
            values = [d[name] for d in chosen]
            bounds[name] = (min(values), max(values))
        result = run_calibration(target_set, len(chosen), bounds, chosen_seed,
                                 designs=chosen, **options)
    elif rounds:
        from ratheal.surrogate.calibration_search import run_guided_calibration

        result = run_guided_calibration(target_set, designs, bounds, rounds, per_round,
                                        seed=chosen_seed, acquisition=acquisition, **options)
    else:
        result = run_calibration(target_set, designs, bounds, chosen_seed, **options)
    if output_format == "table":
        typer.echo(_table(result, designs, target_set, top))
    else:
        _emit(result, output_format, top)
    if result.failed:
        typer.echo(f"warning: {result.failed} design(s) have a failed run; see ranking.csv, "
                   "rerun with --retry-failed", err=True)
        raise typer.Exit(1)
    if result.best is None:
        raise RathealError("no design could be scored")


def _emit(result: CalibrationResult, output_format: str, top: int) -> None:
    """``--format json|csv``."""
    import csv
    import json
    import sys

    from ratheal.training_data.calibration_output import best_document, ranking_rows

    if output_format == "csv":
        csv.writer(sys.stdout, lineterminator="\n").writerows(ranking_rows(result.ranking))
        return
    doc = best_document(result)
    info = result.info
    data = {
        "tag": info["tag"], "designs": info["n_designs"], "seed": info["seed"],
        "scenarios": [s.to_dict() for s in result.targets.scenarios],
        "targets": doc["n_targets"],
        "runs": {k: info[k] for k in ("runs_total", "runs_skipped", "runs_ran_done",
                                      "runs_ran_failed")},
        "wall_seconds": info["wall_seconds"], "best": doc["best"],
        "ranking": _ranking_dicts(result, top),
        "designs_scored": doc["designs_scored"], "designs_failed": doc["designs_failed"],
        "files": {k: str(v) for k, v in result.files.items()}, "search": info,
    }
    typer.echo(json.dumps(data, allow_nan=False))


def _ranking_dicts(result: CalibrationResult, top: int) -> list[dict[str, Any]]:
    import math

    out = []
    for position, d in enumerate(result.ranking[:top], start=1):
        out.append({"rank": position if d.status == "done" else None, "design": d.index,
                    "thresholds": d.thresholds, "status": d.status,
                    **{k: (None if not math.isfinite(v) else v) for k, v in (
                        ("score", d.score), ("mad_percent", d.mad_percent),
                        ("max_abs_percent", d.max_abs_percent), ("mean_abs_z", d.mean_abs_z))},
                    "error": d.error or None})
    return out


def _table(result: CalibrationResult, designs: int, target_set: TargetSet, top: int) -> str:
    """The table output."""
    from ratheal.training_data.calibration import THRESHOLDS, design_variables

    info = result.info
    names = design_variables(result.ranking[0].thresholds) if result.ranking else THRESHOLDS
    scored = sum(1 for d in result.ranking if d.status == "done")
    lines = [
        f"calibration {info['tag']}: {designs} designs × {len(target_set.scenarios)} scenarios "
        f"= {info['runs_total']} runs ({info['runs_skipped']} already stored, "
        f"{info['runs_ran_done']} done and {info['runs_ran_failed']} failed now; "
        f"{info['wall_seconds']:.1f} s); {len(target_set)} targets; {scored} designs scored",
        "score = weighted mean |Kc_sim − Kc_target| (% of intact; for a band target the "
        "shortfall outside it), weights 1/SD",
        f"{'rank':>4} {'design':>6} " + " ".join(f"{_short(t):>13}" for t in names)
        + f" {'score':>8} {'MAD %':>7} {'max %':>7} {'criteria':>8}",
    ]
    for position, d in enumerate(result.ranking[:max(0, top)], start=1):
        if d.status != "done":
            break
        values = " ".join(f"{100 * d.thresholds[t]:>12.3f}%" if t in THRESHOLDS
                          else f"{d.thresholds[t]:>13.4g}" for t in names)
        lines.append(f"{position:>4} {d.index:>6} {values} {_fmt(d.score):>8} "
                     f"{_fmt(d.mad_percent):>7} {_fmt(d.max_abs_percent):>7} "
                     f"{'met' if d.criteria_met else 'missed':>8}")
    for name, path in result.files.items():
        lines.append(f"{name}: {path}")
    return "\n".join(lines)


def _short(name: str) -> str:
    """Last part of a setting path, at most 13 characters, for table headers."""
    return name.rsplit(".", 1)[-1][:13]
