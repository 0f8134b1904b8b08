"""``ratheal grid``: designs of runs, the resumable parallel runner, status and report.

Heavy libraries (numpy, scipy, pandas, joblib, dask, matplotlib) are imported inside the
command functions so that ``ratheal --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ratheal.cli.app import app
from ratheal.cli.output import (
    FormatOpt,
    check_format,
    emit_csv,
    emit_json,
    emit_record_csv,
    warn,
)

if TYPE_CHECKING:  # pragma: no cover
    from ratheal.fe_core.settings import ModelSettings

__all__ = ["grid_app", "run", "status", "report", "designs"]

grid_app = typer.Typer(
    name="grid",
    help=(
        "Training data: design CSVs, a parallel resumable runner (loky or dask), status and a "
        "time-to-heal report.\n\nExample: ratheal grid run --design train --jobs 2"
    ),
    no_args_is_help=True,
)
app.add_typer(grid_app, name="grid")

#: Mesh resolutions accepted by --resolution when the FE core does not list its own.
_RESOLUTIONS = ("coarse", "default", "fine", "finer")

DesignOpt = Annotated[
    str,
    typer.Option(
        "--design", help="'train', 'validation', 'active' (the shipped CSVs) or a design CSV file."
    ),
]
ResolutionOpt = Annotated[
    str, typer.Option("--resolution", help="Mesh resolution: coarse, default, fine or finer.")
]
DaysOpt = Annotated[
    int | None, typer.Option("--days", help="Simulated days (default: the model's 84).")
]
ThresholdsOpt = Annotated[
    str,
    typer.Option(
        "--thresholds",
        help="Tissue-rule preset of the runs: rat (the defaults), paper-rat, sheep or "
        "rat-graded; run keys include it, so presets never mix in a store.",
    ),
]
StoreOpt = Annotated[
    Path | None,
    typer.Option(
        "--store",
        help="Store folder (runs/ and data/); default $RATHEAL_GRID_STORE or the package's "
        "training_data/ folder.",
    ),
]
SimulatorOpt = Annotated[
    str | None,
    typer.Option(
        "--simulator",
        hidden=True,
        help="Testing only: dotted name of a simulator to call instead of the FE model.",
    ),
]


def _settings(resolution: str, days: int | None, thresholds: str = "rat") -> ModelSettings:
    from ratheal.fe_core import settings as fe_settings
    from ratheal.fe_core.errors import InputError

    known = tuple(getattr(fe_settings, "RESOLUTIONS", _RESOLUTIONS))
    if resolution not in known:
        raise InputError(f"--resolution must be one of {', '.join(known)}, got {resolution!r}")
    changes: dict[str, object] = {"mesh": fe_settings.MeshSettings(resolution=resolution),
                                  "rules": fe_settings.threshold_preset(thresholds)}
    if days is not None:
        if days < 1:
            raise InputError(f"--days must be >= 1, got {days}")
        changes["days"] = days
    return fe_settings.ModelSettings().replace(**changes)


def _refuse_other_settings_in_package_store(store: Path | None, settings: ModelSettings,
                                            simulator: str | None) -> None:
    """The package store holds the shipped tables of the default settings: runs with another
    resolution, preset or horizon would rewrite ``data/<design>.parquet`` there, so they need
    their own ``--store``."""
    from ratheal.fe_core.errors import InputError
    from ratheal.fe_core.settings import ModelSettings, settings_hash
    from ratheal.training_data.store import PACKAGE_STORE, default_store_dir

    target = Path(store) if store is not None else default_store_dir()
    if simulator is not None or target.resolve() != PACKAGE_STORE.resolve():
        return
    if settings_hash(settings) != settings_hash(ModelSettings()):
        raise InputError(
            "the package store holds the shipped tables of the default settings; runs with "
            "another --resolution, --thresholds or --days need their own --store DIR"
        )


def _simulator(name: str | None) -> str:
    from ratheal.training_data.simulators import DEFAULT_SIMULATOR

    return name or DEFAULT_SIMULATOR


@grid_app.command("run")
def run(
    design: DesignOpt = "train",
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs", "-j",
            help="Worker processes (default: the number of cores; with --scheduler the "
            "cluster's size rules).",
        ),
    ] = None,
    backend: Annotated[
        str, typer.Option("--backend", help="'loky' (local processes) or 'dask'.")
    ] = "loky",
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Dask scheduler address (with --backend dask); default: a LocalCluster.",
        ),
    ] = None,
    resolution: ResolutionOpt = "default",
    days: DaysOpt = None,
    thresholds: ThresholdsOpt = "rat",
    store: StoreOpt = None,
    retry_failed: Annotated[
        bool, typer.Option("--retry-failed", help="Run again the runs stored as failed.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    output_format: FormatOpt = "table",
    simulator: SimulatorOpt = None,
) -> None:
    """Run the scenarios of a design that are not stored yet, in parallel; store each at once.

    A killed grid loses only the runs in flight: run the same command again to resume.

    Failed runs are stored with their error and skipped unless --retry-failed.

    At the end STORE/data/<design>.parquet and its provenance JSON are rewritten.

    Exit code 1 if any run of the design is stored as failed.

    Example: ratheal grid run --design validation --jobs 2 --resolution coarse
    """
    from joblib import cpu_count

    from ratheal.fe_core.errors import InputError
    from ratheal.training_data.designs import resolve_design
    from ratheal.training_data.runner import BACKENDS, run_design

    check_format(output_format)
    if backend not in BACKENDS:
        raise InputError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if scheduler is not None and backend != "dask":
        raise InputError("--scheduler needs --backend dask")
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    settings = _settings(resolution, days, thresholds)
    _refuse_other_settings_in_package_store(store, settings, simulator)
    chosen = resolve_design(design)
    summary = run_design(
        chosen,
        settings,
        store_dir=store,
        jobs=jobs if jobs is not None else cpu_count(),
        backend=backend,
        scheduler=scheduler,
        simulator=_simulator(simulator),
        retry_failed=retry_failed,
        progress=not quiet,
    )
    state = summary.status
    record = {
        "design": state.design,
        "total": state.total,
        "this_call": {"done": summary.ran_done, "failed": summary.ran_failed,
                      "skipped": summary.skipped},
        "store": {"done": state.done, "failed": state.failed, "pending": state.pending},
        "table": str(state.table),
        "wall_seconds": summary.wall_seconds,
    }
    if output_format == "json":
        emit_json(record)
    elif output_format == "csv":
        emit_record_csv(record)
    else:
        typer.echo(
            f"{state.design}: {state.total} runs; this call: {summary.ran_done} done, "
            f"{summary.ran_failed} failed, {summary.skipped} already stored; store: "
            f"{state.done} done, {state.failed} failed, {state.pending} pending; table "
            f"{state.table} ({summary.wall_seconds:.1f} s)"
        )
    if state.failed:
        warn(f"{state.failed} run(s) failed; see `ratheal grid status`, rerun with "
             "--retry-failed")
        raise typer.Exit(1)


@grid_app.command("status")
def status(
    design: DesignOpt = "train",
    resolution: ResolutionOpt = "default",
    days: DaysOpt = None,
    thresholds: ThresholdsOpt = "rat",
    store: StoreOpt = None,
    output_format: FormatOpt = "table",
    simulator: SimulatorOpt = None,
) -> None:
    """Count the runs of a design stored as done or failed, and those still pending.

    Example: ratheal grid status --design validation
    """
    from ratheal.training_data.designs import resolve_design
    from ratheal.training_data.runner import grid_status

    check_format(output_format)
    state = grid_status(
        resolve_design(design), _settings(resolution, days, thresholds), store,
        _simulator(simulator),
    )
    table = state.table
    if output_format == "json":
        emit_json({
            "design": state.design, "total": state.total, "done": state.done,
            "failed": state.failed, "pending": state.pending, "complete": state.complete,
            "table": str(table), "table_exists": bool(table and table.exists()),
            "median_run_seconds": state.median_run_seconds,
            "pending_worker_hours": state.pending_worker_hours,
            "failures": [{"run_key": k, "scenario": sc, "error": e}
                         for k, sc, e in state.failures],
        })
        return
    if output_format == "csv":
        emit_csv(["run_key", "bodyweight_g", "kax_n_per_mm", "gap_mm", "error"],
                 [[k, sc.get("bodyweight_g"), sc.get("kax_n_per_mm"), sc.get("gap_mm"), e]
                  for k, sc, e in state.failures])
        return
    done = "complete" if state.complete else "incomplete"
    typer.echo(
        f"{state.design}: {state.total} runs: {state.done} done, {state.failed} failed, "
        f"{state.pending} pending ({done})"
    )
    typer.echo(f"table: {table}" + ("" if table and table.exists() else " (not written yet)"))
    if state.pending and state.pending_worker_hours is not None:
        typer.echo(
            f"pending work: ~{state.pending_worker_hours:.1f} worker-hours "
            f"({state.pending} runs × {state.median_run_seconds:.0f} s, the median of the "
            f"{state.done} finished; divide by --jobs for wall time)"
        )
    for key, scenario, error in state.failures[:20]:
        inputs = ", ".join(f"{k}={v:g}" for k, v in scenario.items())
        typer.echo(f"failed {key} ({inputs}): {error}")
    if len(state.failures) > 20:
        typer.echo(f"... and {len(state.failures) - 20} more failed runs")


@grid_app.command("report")
def report(
    design: DesignOpt = "train",
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Also save the time-to-heal heat map (.png, .pdf, .svg)."),
    ] = None,
    resolution: ResolutionOpt = "default",
    days: DaysOpt = None,
    thresholds: ThresholdsOpt = "rat",
    store: StoreOpt = None,
    output_format: FormatOpt = "table",
    simulator: SimulatorOpt = None,
) -> None:
    """Fit fidelity and time to heal over BW × Kax for gaps 1 and 2 mm (the paper's Fig. 6).

    Reads the stored runs (also while a grid is still running).

    Example: ratheal grid report --design train --plot fig6.png
    """
    from ratheal.fe_core.errors import InputError, RathealError
    from ratheal.training_data.designs import resolve_design
    from ratheal.training_data.report import format_report, plot_time_to_heal
    from ratheal.training_data.runner import design_table

    check_format(output_format)
    if plot is not None and plot.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise InputError(f"--plot must end in .png, .pdf or .svg, got {plot.name!r}")
    chosen = resolve_design(design)
    frame = design_table(chosen, _settings(resolution, days, thresholds), store,
                         _simulator(simulator))
    if frame.empty:
        raise RathealError(
            f"no stored runs for design {chosen.name!r} at resolution {resolution!r}; "
            "run `ratheal grid run` first"
        )
    name = chosen.name if simulator is None else f"{chosen.name} [simulator {simulator}]"
    written = plot_time_to_heal(frame, plot, title=f"design {name}") if plot else None
    if output_format == "table":
        typer.echo(format_report(frame, name))
        if written is not None:
            typer.echo(f"plot: {written}")
        return
    from ratheal.training_data.report import REPORT_GAPS_MM
    from ratheal.training_data.store import fit_summary

    rows = [
        [r.run_key, r.bodyweight_g, r.kax_n_per_mm, r.gap_mm, r.status, r.a, r.b, r.t0,
         r.fit_max_error, r.t_heal_days, bool(r.healed) if r.status == "done" else None]
        for r in frame.itertuples(index=False)
    ]
    header = ["run_key", "bodyweight_g", "kax_n_per_mm", "gap_mm", "status", "a", "b", "t0",
              "fit_max_error", "t_heal_days", "healed"]
    if output_format == "csv":
        emit_csv(header, rows)
        return
    emit_json({
        "design": name,
        "runs": len(frame),
        "fit": fit_summary(frame),
        "report_gaps_mm": list(REPORT_GAPS_MM),
        "rows": [dict(zip(header, row, strict=True)) for row in rows],
        "plot": None if written is None else str(written),
    })


@grid_app.command("designs")
def designs(
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Folder for the design CSVs (default: shipped)."),
    ] = None,
    from_plan: Annotated[
        list[Path] | None,
        typer.Option("--from-plan", metavar="PLAN.json",
                     help="Write active.csv (+ active.plans.json) from these retrain plans "
                          "(repeatable) instead of train.csv and validation.csv."),
    ] = None,
    done_in: Annotated[
        Path | None,
        typer.Option("--done-in", metavar="STORE",
                     help="With --from-plan: only the plan runs stored as done in this run "
                          "store folder (e.g. a model store's grid/)."),
    ] = None,
    output_format: FormatOpt = "table",
) -> None:
    """Write the training grid and the Latin-hypercube validation design as CSV files.

    With --from-plan: write the runs that `ratheal retrain` chose by active learning
    (ROOT/plans/*.json) as the design active.csv, with the plans' provenance beside it.

    Example: ratheal grid designs --from-plan ~/.local/share/ratheal/plans/PLAN.json
    --done-in ~/.local/share/ratheal/grid
    """
    from ratheal.fe_core.errors import InputError
    from ratheal.training_data.designs import (
        read_design_csv,
        write_active_design,
        write_designs,
    )

    check_format(output_format)
    if done_in is not None and not from_plan:
        raise InputError("--done-in needs --from-plan")
    if from_plan:
        paths = write_active_design(from_plan, out, done_in=done_in)  # InputError: exit 2
        written = {"active": (paths["active"], len(read_design_csv(paths["active"])))}
    else:
        written = {name: (path, len(read_design_csv(path)))
                   for name, path in write_designs(out).items()}
    if output_format == "json":
        emit_json({name: {"path": str(p), "scenarios": n} for name, (p, n) in written.items()})
    elif output_format == "csv":
        emit_csv(["design", "path", "scenarios"], [[k, str(p), n] for k, (p, n) in written.items()])
    else:
        for name, (path, n) in written.items():
            typer.echo(f"{name}: {n} scenarios -> {path}")
