"""The external fixator on the FE model: pin couplings, frame stiffness, offset tuned to Kax.

Each pin is tied rigidly to the cortex nodes within ``FixatorSettings.pin_coupling_radius_mm``
of its axis — by default those of the one node layer nearest to it (``pin_tie_layers``) —
through both cortices, like a bicortical pin [assume]; its reference point is the attachment
node on the cortex surface at x = r_out, where the beam frame of :mod:`ratheal.fe_core.beams`
starts. The frame, condensed onto
the four attachment nodes, adds a constant dense 24 × 24 block to the stiffness.

The pin offset (free bending length) is solved so that the FE construct — bone fragments plus
fixator with an empty gap — has the requested axial stiffness Kax = F / IFM [assume: how Kax is
matched], where IFM is the relative axial movement of the two gap faces under an axial force on
the proximal reference point (other reference DOFs free, as in the load case).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ratheal.fe_core.beams import (
    build_fixator_frame,
    offset_for_axial_stiffness,
    pin_axial_positions,
)
from ratheal.fe_core.bending import PROXIMAL
from ratheal.fe_core.constraints import ConstrainedSpace, RigidCoupling
from ratheal.fe_core.errors import InputError
from ratheal.fe_core.mesh import CORTEX, TetMesh
from ratheal.fe_core.settings import FixatorSettings

__all__ = [
    "pin_couplings",
    "pin_dofs",
    "FixatorBlock",
    "fixator_block",
    "gap_face_nodes",
    "ifm_vector",
    "OffsetSolution",
    "solve_offset",
    "add_block",
    "EMPTY_GAP_MODULUS_MPA",
]

#: Young's modulus given to healing-region elements for the "empty gap" of the Kax match (MPa).
EMPTY_GAP_MODULUS_MPA = 1e-6


def pin_couplings(mesh: TetMesh, settings: FixatorSettings) -> list[RigidCoupling]:
    """Rigid couplings of each pin to the cortex around it, named ``pin0`` … (by z).

    The tied nodes are the cortex nodes with |y| and |z − z_pin| within the coupling radius;
    where the axial node spacing is larger than that (long elements near the model ends), or
    with ``pin_tie_layers = "nearest_layer"``, the node layer nearest to the pin is tied
    instead.
    """
    r_out = mesh.geometry.cortex_outer_radius_mm
    radius = settings.pin_coupling_radius_mm
    cortex_nodes = np.unique(mesh.elements[mesh.region == CORTEX])
    in_cortex = np.zeros(mesh.n_nodes, dtype=bool)
    in_cortex[cortex_nodes] = True
    healing_nodes = np.unique(mesh.elements[mesh.region != CORTEX])
    couplings = []
    half = mesh.geometry.length_mm / 2
    if settings.pin_tie_layers not in ("within_radius", "nearest_layer"):
        raise InputError(f"unknown pin_tie_layers {settings.pin_tie_layers!r}; choose "
                         "within_radius or nearest_layer")
    for k, z_pin in enumerate(pin_axial_positions(settings)):
        if abs(z_pin) + radius >= half:
            raise InputError(f"pin at z = {z_pin:g} mm leaves the model (half length {half:g})")
        y, z = mesh.nodes[:, 1], mesh.nodes[:, 2]
        strip = in_cortex & (np.abs(y) <= radius)
        chosen = strip & (np.abs(z - z_pin) <= radius)
        if chosen.sum() < 3 or settings.pin_tie_layers == "nearest_layer":
            # Axial node spacing larger than the pin, or one layer asked for: the nearest layer.
            nearest = z[strip][np.argmin(np.abs(z[strip] - z_pin))]
            chosen = strip & (np.abs(z - nearest) <= 1e-9 * half)
        ids = np.nonzero(chosen)[0]
        if ids.size < 3:
            raise InputError(f"pin at z = {z_pin:g} mm ties fewer than 3 nodes; refine the mesh "
                             "or enlarge pin_coupling_radius_mm")
        if np.isin(ids, healing_nodes).any():
            raise InputError(f"pin at z = {z_pin:g} mm lies in the healing region; move the pins "
                             "(FixatorSettings.pin_positions_mm)")
        couplings.append(RigidCoupling(f"pin{k}", ids, (r_out, 0.0, float(z_pin))))
    return couplings


def pin_dofs(space: ConstrainedSpace, n_pins: int) -> np.ndarray:
    """Reduced DOFs of the pin reference points, node-major (the frame's attachment order)."""
    return np.concatenate([space.reference_dofs(f"pin{k}") for k in range(n_pins)])


@dataclass
class FixatorBlock:
    """The fixator's constant contribution: ``K[dofs][:, dofs] += stiffness``."""

    dofs: np.ndarray
    stiffness: np.ndarray
    offset_mm: float

    def apply(self, vectors: np.ndarray) -> np.ndarray:
        """Fixator forces for reduced displacement vectors (n,) or (n, k)."""
        out = np.zeros_like(vectors)
        out[self.dofs] = self.stiffness @ vectors[self.dofs]
        return out


def fixator_block(
    settings: FixatorSettings, offset_mm: float, space: ConstrainedSpace, attach_x_mm: float
) -> FixatorBlock:
    """Frame stiffness condensed onto the pin reference points, at a given offset."""
    frame = build_fixator_frame(settings, offset_mm, None, attach_x_mm)
    return FixatorBlock(pin_dofs(space, frame.n_pins), frame.condensed_stiffness, offset_mm)


def gap_face_nodes(mesh: TetMesh, side: str, tol: float = 1e-9) -> np.ndarray:
    """Cortex nodes on the proximal (z = +gap/2) or distal (z = −gap/2) fragment end face."""
    z_face = mesh.geometry.gap_mm / 2 * (1 if side == "proximal" else -1)
    cortex_nodes = np.unique(mesh.elements[mesh.region == CORTEX])
    z = mesh.nodes[cortex_nodes, 2]
    return cortex_nodes[np.abs(z - z_face) < tol]


def ifm_vector(mesh: TetMesh, space: ConstrainedSpace) -> np.ndarray:
    """Row vector g with ``g @ u_reduced`` = axial IFM (mm): mean u_z of the proximal gap face
    minus that of the distal gap face; positive when the gap opens."""
    weights = np.zeros(space.n_full)
    for side, sign in (("proximal", 1.0), ("distal", -1.0)):
        nodes = gap_face_nodes(mesh, side)
        weights[3 * nodes + 2] += sign / nodes.size
    return np.asarray(space.transform.T @ weights).ravel()


@dataclass
class OffsetSolution:
    """Result of matching the FE construct's axial stiffness to a requested Kax."""

    offset_mm: float
    kax_requested_n_per_mm: float
    kax_fe_n_per_mm: float
    beam_estimate_offset_mm: float
    evaluations: int


def solve_offset(
    kax_n_per_mm: float,
    settings: FixatorSettings,
    space: ConstrainedSpace,
    empty_matrix,
    ifm_row: np.ndarray,
    attach_x_mm: float,
    solver_factory,
) -> OffsetSolution:
    """Pin offset at which the FE construct with an empty gap has axial stiffness Kax.

    One factorization at the beam-theory offset, then every trial offset is an exact rank-24
    (Sherman–Morrison–Woodbury) update, so the root search costs a few small dense solves.

    Parameters
    ----------
    kax_n_per_mm : float
        Requested axial stiffness.
    settings : FixatorSettings
    space : ConstrainedSpace
        With the proximal reference point and the pin couplings.
    empty_matrix : scipy.sparse.csr_matrix
        Bone stiffness with the healing region empty (pattern includes the pin block).
    ifm_row : ndarray
        From :func:`ifm_vector`.
    attach_x_mm : float
        x of the pin attachment nodes.
    solver_factory : callable
        Returns a new :class:`~ratheal.fe_core.solver.LinearSolver`.
    """
    estimate = offset_for_axial_stiffness(
        kax_n_per_mm, settings, attach_x_mm, motion="free"
    )
    reference = fixator_block(settings, estimate, space, attach_x_mm)
    matrix = empty_matrix.copy()
    add_block(matrix, reference.dofs, reference.stiffness)
    solver = solver_factory()
    solver.factorize(matrix)
    load = np.zeros(space.n_reduced)
    load[space.reference_dofs(PROXIMAL)[2]] = -1.0  # 1 N axial compression
    y = solver.solve(load)
    n_pin = reference.dofs.size
    selector = np.zeros((space.n_reduced, n_pin))
    selector[reference.dofs, np.arange(n_pin)] = 1.0
    z = solver.solve(selector).reshape(space.n_reduced, n_pin)
    g_y = float(ifm_row @ y)
    g_z = ifm_row @ z
    pz = z[reference.dofs]  # P^T Z
    py = y[reference.dofs]
    count = {"n": 0}

    def kax_at(offset: float) -> float:
        count["n"] += 1
        delta = fixator_block(settings, offset, space, attach_x_mm).stiffness - reference.stiffness
        correction = np.linalg.solve(np.eye(n_pin) + delta @ pz, delta @ py)
        ifm = g_y - g_z @ correction
        return 1.0 / abs(ifm)

    def log_ratio(offset: float) -> float:
        return math.log(kax_at(offset) / kax_n_per_mm)

    low = settings.offset_bounds_mm[0]
    high = min(settings.offset_bounds_mm[1], estimate * 1.2)
    f_low, f_high = log_ratio(low), log_ratio(high)
    if f_low < 0 or f_high > 0:
        raise InputError(
            f"Kax = {kax_n_per_mm:g} N/mm cannot be reached with pin offsets "
            f"{low:g}–{high:g} mm (FE construct {kax_at(high):.3g}–{kax_at(low):.3g} N/mm)"
        )
    offset = scipy.optimize.brentq(
        log_ratio, low, high, xtol=1e-10, rtol=settings.kax_rel_tol / 10
    )
    return OffsetSolution(float(offset), kax_n_per_mm, kax_at(offset), estimate, count["n"])


def add_block(matrix, dofs: np.ndarray, block: np.ndarray) -> None:
    """Add a dense block in place to a CSR matrix whose pattern already holds those entries."""
    rows = np.repeat(dofs, dofs.size)
    cols = np.tile(dofs, dofs.size)
    starts = matrix.indptr[rows]
    ends = matrix.indptr[rows + 1]
    positions = np.empty(rows.size, dtype=np.int64)
    for i in range(rows.size):  # 576 entries; a loop over a dense block is fine
        segment = matrix.indices[starts[i]:ends[i]]
        j = np.searchsorted(segment, cols[i])
        if j >= segment.size or segment[j] != cols[i]:
            raise ValueError("fixator block outside the matrix pattern")
        positions[i] = starts[i] + j
    matrix.data[positions] += block.ravel()
