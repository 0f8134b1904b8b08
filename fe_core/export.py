"""Export meshes and fields to VTU (meshio) and ParaView time series (PVD)."""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ratheal.fe_core.errors import InputError
from ratheal.fe_core.mesh import REGION_NAMES, TetMesh

__all__ = ["write_vtu", "write_pvd"]


def _check_target(path: Path, suffix: str) -> Path:
    path = Path(path)
    if path.suffix.lower() != suffix:
        raise InputError(f"export file must end in {suffix}, got {str(path)!r}")
    if path.parent and not path.parent.exists():
        raise InputError(f"folder {str(path.parent)!r} does not exist")
    return path


def write_vtu(
    path: str | os.PathLike,
    mesh: TetMesh,
    cell_data: dict[str, np.ndarray] | None = None,
    point_data: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write ``mesh`` as quadratic tetrahedra (VTK_QUADRATIC_TETRA) with fields.

    Parameters
    ----------
    path : path-like
        Target ``.vtu`` file.
    mesh : TetMesh
    cell_data : dict, optional
        Per-element arrays, shape (n_elements,) or (n_elements, k) or (n_elements, 3, 3).
        The element region code is always written as ``region`` (see ``region_names`` in the
        file's field data).
    point_data : dict, optional
        Per-node arrays, e.g. the displacement (n_nodes, 3).
    """
    import meshio

    target = _check_target(Path(path), ".vtu")
    cells = {"region": mesh.region.astype(np.int32)}
    for name, values in (cell_data or {}).items():
        values = np.asarray(values)
        if values.shape[0] != mesh.n_elements:
            raise ValueError(f"cell field {name!r} has {values.shape[0]} rows, not elements")
        cells[name] = values.reshape(mesh.n_elements, -1) if values.ndim > 2 else values
    points = {k: np.asarray(v) for k, v in (point_data or {}).items()}
    out = meshio.Mesh(
        mesh.nodes,
        [("tetra10", mesh.elements)],
        point_data=points,
        cell_data={k: [v] for k, v in cells.items()},
        field_data={f"region_{code}_{name}": np.array([code, 3]) for code, name in
                    REGION_NAMES.items()},
    )
    tmp = target.with_name(target.name + ".tmp")
    meshio.write(tmp, out, file_format="vtu")
    os.replace(tmp, target)
    return target


def write_pvd(path: str | os.PathLike, entries: list[tuple[float, str]]) -> Path:
    """Write a ParaView collection (``.pvd``) of (time, relative VTU file name) entries."""
    target = _check_target(Path(path), ".pvd")
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for time_value, name in entries:
        lines.append(f'    <DataSet timestep="{time_value:g}" group="" part="0" '
                     f"file={quoteattr(name)}/>")
    lines += ["  </Collection>", "</VTKFile>", ""]
    target.write_text("\n".join(lines))
    return target
