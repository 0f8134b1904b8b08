"""``ratheal bending-test``: the virtual cantilever test of the material models."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ratheal.cli.app import app
from ratheal.cli.output import FormatOpt, check_format, emit_json, emit_record_csv, emit_table

__all__ = ["bending_test"]


@app.command("bending-test")
def bending_test(
    model: Annotated[
        str, typer.Option(help="Material model: intact, woven-callus or flexible-callus.")
    ] = "intact",
    resolution: Annotated[
        str, typer.Option(help="Mesh resolution: coarse, default, fine or finer.")
    ] = "default",
    element_size: Annotated[
        float | None,
        typer.Option("--element-size", help="Explicit element size near the gap in mm "
                     "(overrides --resolution)."),
    ] = None,
    axis: Annotated[str, typer.Option(help="Deflection direction: x, y or both.")] = "both",
    output_format: FormatOpt = "table",
    export: Annotated[
        Path | None, typer.Option(help="Write mesh and fields to this .vtu file (ParaView).")
    ] = None,
    solver: Annotated[str, typer.Option(help="Linear solver: auto, pardiso or superlu.")] = "auto",
) -> None:
    """Bending stiffness EI and Kc (% of intact) of a material-verification model.

    The distal end is clamped, the proximal end rigidly coupled to a reference point that is
    deflected transversely; EI = F·l³/(3·U) (Wehner et al. 2014, Eq. 1).

    Example: ratheal bending-test --model flexible-callus --format json
    """
    from ratheal.fe_core.errors import InputError
    from ratheal.fe_core.geometry import MATERIAL_MODELS
    from ratheal.fe_core.mesh import layout_for
    from ratheal.fe_core.models import run_bending_test
    from ratheal.fe_core.settings import MeshSettings, ModelSettings

    check_format(output_format)
    if model not in MATERIAL_MODELS:
        raise InputError(f"unknown model {model!r}; choose one of {', '.join(MATERIAL_MODELS)}")
    axes = {"x": ("x",), "y": ("y",), "both": ("x", "y")}.get(axis)
    if axes is None:
        raise InputError(f"unknown axis {axis!r}; choose x, y or both")
    layout_for(resolution, element_size)  # validates before any work
    if export is not None and export.suffix.lower() != ".vtu":
        raise InputError(f"--export must name a .vtu file, got {str(export)!r}")
    settings = ModelSettings(mesh=MeshSettings(resolution=resolution,
                                               element_size_mm=element_size))
    report = run_bending_test(model, settings, axes, solver, keep_fields=export is not None)
    if export is not None:
        from ratheal.fe_core.export import write_vtu

        cell = {
            "tissue": report.fields["tissue"],
            "youngs_modulus_mpa": report.fields["youngs_modulus_mpa"],
            "poissons_ratio": report.fields["poissons_ratio"],
        }
        point = {}
        for a in axes:
            cell[f"strain_{a}"] = report.fields["strain"][a]
            point[f"displacement_{a}"] = report.fields["displacement"][a]
        write_vtu(export, report.mesh, cell, point)
    if output_format in ("json", "csv"):
        data = report.to_dict() | ({"export": str(export)} if export else {})
        if output_format == "json":
            emit_json(data)
        else:
            emit_record_csv(data)
        return
    rows = [("model", report.model), ("resolution", report.resolution)]
    for a in axes:
        rows.append((f"EI {a} (N*mm^2)", f"{report.ei_nmm2[a]:,.0f}"))
        rows.append((f"Kc {a} (% of intact)", f"{report.kc_percent[a]:.2f}"))
    rows += [("dofs", str(report.dofs)), ("elements", str(report.elements)),
             ("solver", report.solver), ("seconds", f"{report.seconds:.2f}")]
    if export:
        rows.append(("export", str(export)))
    emit_table(rows)
