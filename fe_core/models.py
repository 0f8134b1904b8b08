"""The three material-verification models of docs/MODEL.md §2 and their bending test."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ratheal.fe_core.bending import AXES, BendingTest
from ratheal.fe_core.errors import InputError
from ratheal.fe_core.geometry import (
    MATERIAL_MODELS,
    OsteotomyGeometry,
    callus_geometry,
    intact_geometry,
)
from ratheal.fe_core.materials import TISSUE_CODES, element_properties
from ratheal.fe_core.mesh import CORTEX, ENDOSTEAL, GAP, PERIOSTEAL, TetMesh, build_mesh, layout_for
from ratheal.fe_core.settings import ModelSettings
from ratheal.fe_core.solver import make_solver

__all__ = ["model_geometry", "model_tissues", "BendingReport", "run_bending_test"]

#: Callus index of models 2 and 3 [paper].
CALLUS_INDEX = {"woven-callus": 1.5, "flexible-callus": 2.0}
#: Osteotomy gap of models 2 and 3 (mm) [paper: model 3; assume: model 2].
MODEL_GAP_MM = 1.0


def model_geometry(name: str, settings: ModelSettings) -> OsteotomyGeometry:
    """Geometry of a material-verification model by name."""
    if name not in MATERIAL_MODELS:
        raise InputError(f"unknown model {name!r}; choose one of {', '.join(MATERIAL_MODELS)}")
    if name == "intact":
        return intact_geometry(settings.geometry)
    return callus_geometry(CALLUS_INDEX[name], MODEL_GAP_MM, settings.geometry)


def model_tissues(name: str, mesh: TetMesh) -> np.ndarray:
    """Pure-tissue code per element (:data:`~ratheal.fe_core.materials.TISSUE_CODES`).

    - intact: cortical bone;
    - woven-callus: cortex cortical, the whole callus (periosteal, gap, endosteal) woven bone;
    - flexible-callus: woven bone except at the fracture line (|z| < gap/2), where the
      periosteal part is cartilage and the gap and endosteal parts connective tissue [paper].
    """
    tissue = np.full(mesh.n_elements, TISSUE_CODES["cortical"])
    callus = np.isin(mesh.region, [PERIOSTEAL, GAP, ENDOSTEAL])
    tissue[callus] = TISSUE_CODES["woven_bone"]
    if name == "flexible-callus":
        z_centroid = mesh.nodes[mesh.elements[:, :4], 2].mean(axis=1)
        line = np.abs(z_centroid) < mesh.geometry.gap_mm / 2
        tissue[line & (mesh.region == PERIOSTEAL)] = TISSUE_CODES["cartilage"]
        tissue[line & np.isin(mesh.region, [GAP, ENDOSTEAL])] = TISSUE_CODES["connective"]
    tissue[mesh.region == CORTEX] = TISSUE_CODES["cortical"]
    return tissue


@dataclass
class BendingReport:
    """Result of ``ratheal bending-test``."""

    model: str
    resolution: str
    ei_nmm2: dict[str, float]
    ei_intact_nmm2: dict[str, float]
    kc_percent: dict[str, float]
    dofs: int
    elements: int
    seconds: float
    solver: str
    mesh: TetMesh | None = field(default=None, repr=False)
    fields: dict[str, Any] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (without the mesh and fields)."""
        return {
            "model": self.model,
            "resolution": self.resolution,
            "ei_nmm2": self.ei_nmm2,
            "ei_intact_nmm2": self.ei_intact_nmm2,
            "kc_percent": self.kc_percent,
            "dofs": self.dofs,
            "elements": self.elements,
            "seconds": self.seconds,
            "solver": self.solver,
        }


def run_bending_test(
    name: str,
    settings: ModelSettings | None = None,
    axes: tuple[str, ...] = AXES,
    solver: str = "auto",
    keep_fields: bool = False,
) -> BendingReport:
    """Run the cantilever bending test of a material model and of the intact reference.

    Parameters
    ----------
    name : str
        ``"intact"``, ``"woven-callus"`` or ``"flexible-callus"``.
    settings : ModelSettings, optional
        Materials, geometry and mesh resolution.
    axes : tuple of str
        Deflection directions, ``("x",)``, ``("y",)`` or both.
    solver : str
        Linear solver name (see :func:`ratheal.fe_core.solver.make_solver`).
    keep_fields : bool
        Keep the mesh, per-element properties, strains and displacements for export.
    """
    settings = settings or ModelSettings()
    start = time.perf_counter()
    layout = layout_for(settings.mesh.resolution, settings.mesh.element_size_mm)
    linear = make_solver(solver)

    def one(model: str) -> tuple[dict[str, float], BendingTest, np.ndarray, tuple]:
        mesh = build_mesh(model_geometry(model, settings), layout)
        tissue = model_tissues(model, mesh)
        youngs, poisson = element_properties(tissue, settings.materials)
        test = BendingTest(mesh, linear)
        ei, u = test.run(youngs, poisson, axes)
        return ei, test, u, (tissue, youngs, poisson)

    ei, test, u, props = one(name)
    ei_intact = ei if name == "intact" else one("intact")[0]
    kc = {axis: 100.0 * ei[axis] / ei_intact[axis] for axis in axes}
    report = BendingReport(
        model=name,
        resolution=settings.mesh.resolution
        if settings.mesh.element_size_mm is None
        else f"size={settings.mesh.element_size_mm:g}mm",
        ei_nmm2=ei,
        ei_intact_nmm2=ei_intact,
        kc_percent=kc,
        dofs=test.space.n_reduced,
        elements=test.mesh.n_elements,
        seconds=time.perf_counter() - start,
        solver=linear.name,
    )
    if keep_fields:
        tissue, youngs, poisson = props
        displacement = test.space.expand(u)  # (n_nodes, 3, k)
        report.mesh = test.mesh
        report.fields = {
            "tissue": tissue,
            "youngs_modulus_mpa": youngs,
            "poissons_ratio": poisson,
            "displacement": {a: displacement[:, :, i] for i, a in enumerate(axes)},
            "strain": {
                a: test.operator.strains(displacement[:, :, i]) for i, a in enumerate(axes)
            },
        }
    return report
