"""3D beam elements and the unilateral external-fixator frame (docs/MODEL.md §5).

The paper models "the external fixator and the fixator pins ... with 2-node beam elements with
six degrees of freedom at each node, allowing the simulation of various fixation stabilities by
changing the free bending length (offset) of the pins" [paper]. Pin and bar geometry, materials
and the beam theory are [assume] settings of :class:`~ratheal.fe_core.settings.FixatorSettings`.

Conventions
-----------
- Units mm, N, MPa. Nodal DOF order ``(ux, uy, uz, rx, ry, rz)``; a 2-node element has 12 DOF
  ordered node 1 then node 2; an assembled vector is node-major (node i owns ``6i … 6i+5``).
  Rotations are small rotations (radians) about the global axes.
- Element local axes: ``x'`` from node 1 to node 2; ``y'`` is the part of the ``up`` vector
  normal to ``x'``; ``z' = x' × y'``. ``iy`` is the second moment about ``y'`` (bending in the
  ``x'z'`` plane), ``iz`` about ``z'`` (bending in the ``x'y'`` plane).
- **Beam theory**: Timoshenko (shear-deformable) when a shear coefficient κ is given, with the
  exact two-node stiffness of Przemieniecki, *Theory of Matrix Structural Analysis* (1968,
  §5.6), Φ = 12·E·I / (κ·G·A·L²); Euler–Bernoulli when κ is ``None`` (Φ = 0). Both are exact for
  nodal loads on a prismatic member, so one element per member suffices for stiffness;
  ``FixatorSettings.elements_per_pin`` only adds nodes along the pins (for output).

The fixator frame
-----------------
A unilateral frame in the x–z plane; the bone axis is the global z axis (x = y = 0). Pin ``i``
starts at its bone attachment node ``(attach_x_mm, 0, z_i)`` and runs along +x over its free
bending length ``offset_mm`` to the bar at ``x = attach_x_mm + offset_mm`` [paper: the offset sets
the stiffness]; the bar runs along z through the outer pin ends, one element between
neighbouring pins (it does not overhang the outer pins [assume]). The bar section is a
rectangle of ``bar_width_mm`` along global x (in the frame plane) by ``bar_height_mm`` along
global y [assume]. The frame is statically condensed onto the attachment nodes
(:attr:`FixatorFrame.condensed_stiffness`); the bone model ties each attachment node rigidly to
the cortex around its pin and adds that matrix to the bone system.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
import scipy.optimize
from numpy.typing import ArrayLike, NDArray

from ratheal.fe_core.errors import InputError, RathealError, require_finite, require_positive
from ratheal.fe_core.settings import FixatorSettings

__all__ = [
    "BeamSection",
    "circular_section",
    "rectangular_section",
    "rectangle_torsion_constant",
    "cowper_shear_coefficient",
    "shear_modulus",
    "element_axes",
    "beam_element_stiffness",
    "FixatorFrame",
    "pin_axial_positions",
    "build_fixator_frame",
    "rigid_fragment_map",
    "axial_stiffness",
    "axial_stiffness_curve",
    "offset_for_axial_stiffness",
]

FragmentMotion = Literal["guided", "free"]


# --- sections -------------------------------------------------------------------------------


@dataclass(frozen=True)
class BeamSection:
    """Section constants of a prismatic beam (mm², mm⁴).

    Attributes
    ----------
    area : float
        Cross-section area A.
    iy, iz : float
        Second moments about the local ``y'`` and ``z'`` axes.
    j : float
        Saint-Venant torsion constant J (GJ = torsional rigidity).
    shape : {"circle", "rectangle"}
        Used to pick Cowper's shear coefficient.
    """

    area: float
    iy: float
    iz: float
    j: float
    shape: Literal["circle", "rectangle"]


def circular_section(diameter_mm: float) -> BeamSection:
    """Solid circle: A = πd²/4, I = πd⁴/64, J = πd⁴/32 (exact)."""
    d = require_positive("diameter_mm", diameter_mm)
    i = math.pi * d**4 / 64.0
    return BeamSection(math.pi * d**2 / 4.0, i, i, 2.0 * i, "circle")


def rectangle_torsion_constant(
    side_a_mm: float,
    side_b_mm: float,
    method: Literal["series", "roark"] = "series",
    terms: int = 50,
) -> float:
    """Saint-Venant torsion constant J of a solid rectangle.

    Parameters
    ----------
    side_a_mm, side_b_mm : float
        The two side lengths (any order).
    method : {"series", "roark"}
        ``"series"``: the exact Saint-Venant series (Timoshenko & Goodier, *Theory of
        Elasticity*, 3rd ed. 1970, §109), with long side ``a``, short side ``b``:
        ``J = a·b³/3 · [1 − (192/π⁵)(b/a) Σ_{n odd} tanh(nπa/2b)/n⁵]``.
        ``"roark"``: the approximation of Roark's *Formulas for Stress and Strain* (Young &
        Budynas, 7th ed. 2002, Table 10.7, case 4), with half sides ``a ≥ b``:
        ``J = a·b³·[16/3 − 3.36 (b/a)(1 − b⁴/(12a⁴))]``, within about 0.2 % of the series
        (0.14083 vs 0.14058 · s⁴ for a square of side s).
    terms : int
        Number of odd terms of the series (it converges as 1/n⁵).

    Returns
    -------
    float
        J in mm⁴.
    """
    a = require_positive("side_a_mm", side_a_mm)
    b = require_positive("side_b_mm", side_b_mm)
    a, b = max(a, b), min(a, b)
    if method == "series":
        n = np.arange(1, 2 * terms, 2, dtype=float)
        series = np.sum(np.tanh(n * math.pi * a / (2.0 * b)) / n**5)
        return a * b**3 / 3.0 * (1.0 - 192.0 / math.pi**5 * (b / a) * series)
    if method == "roark":
        ha, hb = a / 2.0, b / 2.0
        return ha * hb**3 * (16.0 / 3.0 - 3.36 * (hb / ha) * (1.0 - hb**4 / (12.0 * ha**4)))
    raise InputError(f"method must be 'series' or 'roark', got {method!r}")


def rectangular_section(
    width_mm: float, height_mm: float, torsion: Literal["series", "roark"] = "series"
) -> BeamSection:
    """Solid rectangle with ``width_mm`` along local ``y'`` and ``height_mm`` along ``z'``.

    ``iy = width·height³/12`` (about ``y'``), ``iz = height·width³/12`` (about ``z'``); J from
    :func:`rectangle_torsion_constant`.
    """
    w = require_positive("width_mm", width_mm)
    h = require_positive("height_mm", height_mm)
    return BeamSection(
        w * h,
        w * h**3 / 12.0,
        h * w**3 / 12.0,
        rectangle_torsion_constant(w, h, torsion),
        "rectangle",
    )


def cowper_shear_coefficient(shape: Literal["circle", "rectangle"], poissons_ratio: float) -> float:
    """Timoshenko shear coefficient κ of Cowper (1966, J Appl Mech 33:335, Table 1).

    Solid circle κ = 6(1+ν)/(7+6ν) (0.886 at ν = 0.3); solid rectangle
    κ = 10(1+ν)/(12+11ν) (0.850 at ν = 0.3).
    """
    nu = require_finite("poissons_ratio", poissons_ratio)
    if shape == "circle":
        return 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)
    if shape == "rectangle":
        return 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu)
    raise InputError(f"shape must be 'circle' or 'rectangle', got {shape!r}")


def shear_modulus(youngs_modulus_mpa: float, poissons_ratio: float) -> float:
    """Isotropic shear modulus G = E / (2(1+ν))."""
    return youngs_modulus_mpa / (2.0 * (1.0 + poissons_ratio))


# --- element --------------------------------------------------------------------------------


def element_axes(
    x1: ArrayLike, x2: ArrayLike, up: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Local axes and lengths of beam elements.

    Parameters
    ----------
    x1, x2 : array_like, shape (3,) or (m, 3)
        End nodes.
    up : array_like, shape (3,) or (m, 3), optional
        A vector not parallel to the element; its part normal to ``x'`` is ``y'``. Default: the
        global axis least aligned with the element (first of x, y, z on ties).

    Returns
    -------
    rotation : ndarray, shape (m, 3, 3)
        Rows are the local axes ``x', y', z'`` in global components (global → local).
    length : ndarray, shape (m,)
    """
    p1 = np.atleast_2d(np.asarray(x1, dtype=float))
    p2 = np.atleast_2d(np.asarray(x2, dtype=float))
    p1, p2 = np.broadcast_arrays(p1, p2)
    d = p2 - p1
    length = np.linalg.norm(d, axis=1)
    if np.any(~np.isfinite(length)) or np.any(length <= 0):
        raise RathealError("beam elements need two distinct, finite end nodes")
    e1 = d / length[:, None]
    if up is None:
        v = np.eye(3)[np.argmin(np.abs(e1), axis=1)]
    else:
        v = np.broadcast_to(np.atleast_2d(np.asarray(up, dtype=float)), e1.shape)
    v_norm = np.linalg.norm(v, axis=1)
    v = v - np.sum(v * e1, axis=1)[:, None] * e1
    nv = np.linalg.norm(v, axis=1)
    if np.any(~(nv > 1e-9 * v_norm)):
        raise RathealError("the 'up' vector must not be parallel to the beam element")
    e2 = v / nv[:, None]
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=1), length


def beam_element_stiffness(
    x1: ArrayLike,
    x2: ArrayLike,
    E: ArrayLike,
    G: ArrayLike,
    area: ArrayLike,
    Iy: ArrayLike,
    Iz: ArrayLike,
    J: ArrayLike,
    up: ArrayLike | None = None,
    *,
    shear_coefficient: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Global 12×12 stiffness of 2-node, 6-DOF-per-node 3D beam elements.

    Parameters
    ----------
    x1, x2 : array_like, shape (3,) or (m, 3)
        End-node coordinates (mm).
    E, G : array_like, scalar or (m,)
        Young's and shear modulus (MPa).
    area, Iy, Iz, J : array_like, scalar or (m,)
        Section area (mm²), second moments about local ``y'``/``z'`` and torsion constant
        (mm⁴); see :func:`element_axes` for the local axes.
    up : array_like, optional
        Orientation vector defining local ``y'`` (see :func:`element_axes`).
    shear_coefficient : array_like, optional, keyword-only
        Timoshenko shear coefficient κ (e.g. :func:`cowper_shear_coefficient`), same in both
        bending planes; ``None`` gives Euler–Bernoulli beams.

    Returns
    -------
    ndarray, shape (12, 12) for one element or (m, 12, 12)
        Symmetric stiffness in global coordinates, DOF order per node (ux, uy, uz, rx, ry, rz).

    Notes
    -----
    Local stiffness after Przemieniecki (1968, §5.6): axial EA/L, torsion GJ/L, and per
    bending plane ``EI/((1+Φ)L³)·[[12, 6L, −12, 6L], [6L, (4+Φ)L², −6L, (2−Φ)L²], …]`` with
    Φ = 12EI/(κGAL²) (Φ = 0 for Euler–Bernoulli); signs of the ``x'z'`` plane follow
    θy = −dw/dx. The element is exact for end loads: a clamped cantilever gives
    δ = PL³/(3EI) + PL/(κGA).
    """
    single = np.asarray(x1).ndim == 1 and np.asarray(x2).ndim == 1
    rot, length = element_axes(x1, x2, up)
    m = length.shape[0]

    def per_element(name: str, value: ArrayLike) -> NDArray[np.float64]:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (m,))
        if np.any(~np.isfinite(arr)) or np.any(arr <= 0):
            raise RathealError(f"{name} must be finite and > 0")
        return arr

    E_, G_ = per_element("E", E), per_element("G", G)
    A_, Iy_, Iz_, J_ = (
        per_element("area", area),
        per_element("Iy", Iy),
        per_element("Iz", Iz),
        per_element("J", J),
    )
    L = length
    if shear_coefficient is None:
        phi_y = phi_z = np.zeros(m)
    else:
        kappa = per_element("shear_coefficient", shear_coefficient)
        phi_y = 12.0 * E_ * Iz_ / (kappa * G_ * A_ * L**2)  # x'y' plane (v, θz)
        phi_z = 12.0 * E_ * Iy_ / (kappa * G_ * A_ * L**2)  # x'z' plane (w, θy)

    k = _local_stiffness(L, E_ * A_ / L, G_ * J_ / L, E_ * Iz_, E_ * Iy_, phi_y, phi_z)

    t = np.zeros((m, 12, 12))
    for block in range(4):
        s = slice(3 * block, 3 * block + 3)
        t[:, s, s] = rot
    kg = np.einsum("mji,mjk,mkl->mil", t, k, t)
    kg = 0.5 * (kg + np.swapaxes(kg, 1, 2))
    return kg[0] if single else kg


def _local_stiffness(L: NDArray[np.float64], ea: NDArray[np.float64], gj: NDArray[np.float64],
                     ei_z: NDArray[np.float64], ei_y: NDArray[np.float64],
                     phi_y: NDArray[np.float64], phi_z: NDArray[np.float64]
                     ) -> NDArray[np.float64]:
    """The 12×12 local stiffness of each element (see :func:`beam_element_stiffness`): axial
    EA/L, torsion GJ/L and bending with EIz (x'y' plane) and EIy (x'z' plane)."""
    m = L.shape[0]
    k = np.zeros((m, 12, 12))
    k[:, 0, 0] = k[:, 6, 6] = ea
    k[:, 0, 6] = -ea
    k[:, 3, 3] = k[:, 9, 9] = gj
    k[:, 3, 9] = -gj
    # bending in x'y' (v = DOF 1/7, θz = DOF 5/11)
    a = ei_z / ((1.0 + phi_y) * L**3)
    k[:, 1, 1] = k[:, 7, 7] = 12.0 * a
    k[:, 1, 7] = -12.0 * a
    k[:, 1, 5] = k[:, 1, 11] = 6.0 * L * a
    k[:, 5, 7] = k[:, 7, 11] = -6.0 * L * a
    k[:, 5, 5] = k[:, 11, 11] = (4.0 + phi_y) * L**2 * a
    k[:, 5, 11] = (2.0 - phi_y) * L**2 * a
    # bending in x'z' (w = DOF 2/8, θy = DOF 4/10)
    b = ei_y / ((1.0 + phi_z) * L**3)
    k[:, 2, 2] = k[:, 8, 8] = 12.0 * b
    k[:, 2, 8] = -12.0 * b
    k[:, 2, 4] = k[:, 2, 10] = -6.0 * L * b
    k[:, 4, 8] = k[:, 8, 10] = 6.0 * L * b
    k[:, 4, 4] = k[:, 10, 10] = (4.0 + phi_z) * L**2 * b
    k[:, 4, 10] = (2.0 - phi_z) * L**2 * b
    upper = np.triu(k, 1)
    return k + np.swapaxes(upper, 1, 2) - np.tril(k, -1)


# --- frame ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FixatorFrame:
    """An assembled fixator frame and its condensation onto the pin attachment nodes.

    Attributes
    ----------
    nodes : ndarray, shape (N, 3)
        All frame nodes; the first ``n_pins`` are the attachment nodes, in the order of
        ``pin_z_mm``.
    elements : ndarray of int, shape (m, 2)
        Node indices of the beam elements.
    element_kind : ndarray of str, shape (m,)
        ``"pin"`` or ``"bar"``.
    pin_z_mm : ndarray, shape (n_pins,)
        Axial position of each pin (global z).
    offset_mm, attach_x_mm : float
        Free bending length of the pins and x of the attachment nodes (bone axis at x = 0).
    stiffness : ndarray, shape (6N, 6N)
        Full frame stiffness (free-free, singular).
    condensed_stiffness : ndarray, shape (6·n_pins, 6·n_pins)
        Static condensation onto the attachment nodes (node-major, DOF order
        ``ux, uy, uz, rx, ry, rz``): symmetric positive semi-definite with the six rigid-body
        modes as its null space (for two or more pins).
    recovery : ndarray, shape (6(N − n_pins), 6·n_pins)
        Interior displacements from attachment displacements: ``u_int = recovery @ u_att``.
    """

    nodes: NDArray[np.float64]
    elements: NDArray[np.int64]
    element_kind: NDArray[np.str_]
    pin_z_mm: NDArray[np.float64]
    offset_mm: float
    attach_x_mm: float
    stiffness: NDArray[np.float64]
    condensed_stiffness: NDArray[np.float64]
    recovery: NDArray[np.float64]

    @property
    def n_pins(self) -> int:
        """Number of pins (= attachment nodes)."""
        return int(self.pin_z_mm.shape[0])

    @property
    def attachment_coordinates(self) -> NDArray[np.float64]:
        """Coordinates of the attachment nodes, shape (n_pins, 3)."""
        return self.nodes[: self.n_pins]

    def expand(self, u_attachment: ArrayLike) -> NDArray[np.float64]:
        """Displacements of all frame nodes, shape (N, 6), from the attachment DOFs.

        Parameters
        ----------
        u_attachment : array_like, shape (6·n_pins,) or (n_pins, 6)
        """
        u_m = np.asarray(u_attachment, dtype=float).reshape(-1)
        if u_m.shape[0] != 6 * self.n_pins:
            raise RathealError(f"expected {6 * self.n_pins} attachment DOFs, got {u_m.shape[0]}")
        return np.concatenate([u_m, self.recovery @ u_m]).reshape(-1, 6)

    def attachment_forces(self, u_attachment: ArrayLike) -> NDArray[np.float64]:
        """Forces/moments the frame exerts back, ``K_c @ u``, shape (6·n_pins,)."""
        return self.condensed_stiffness @ np.asarray(u_attachment, dtype=float).reshape(-1)


def pin_axial_positions(settings: FixatorSettings) -> tuple[float, ...]:
    """Pin z positions from ``settings.pin_positions_mm``, mirrored on both fragments.

    ``pin_positions_mm`` are distances from the osteotomy centre (z = 0) [assume]; the result
    is sorted, e.g. ``(−10, −7, 7, 10)`` for the defaults.
    """
    distances = sorted(require_positive("pin position", p) for p in settings.pin_positions_mm)
    if not distances:
        raise InputError("FixatorSettings.pin_positions_mm is empty")
    return tuple([-d for d in reversed(distances)] + distances)


def _frame_properties(settings: FixatorSettings) -> dict[str, tuple[float, ...]]:
    pin = circular_section(settings.pin_diameter_mm)
    bar = rectangular_section(settings.bar_width_mm, settings.bar_height_mm)
    e_pin = require_positive("pin_youngs_modulus_mpa", settings.pin_youngs_modulus_mpa)
    e_bar = require_positive("bar_youngs_modulus_mpa", settings.bar_youngs_modulus_mpa)
    g_pin = shear_modulus(e_pin, settings.pin_poissons_ratio)
    g_bar = shear_modulus(e_bar, settings.bar_poissons_ratio)
    if settings.beam_theory == "timoshenko":
        k_pin = cowper_shear_coefficient("circle", settings.pin_poissons_ratio)
        k_bar = cowper_shear_coefficient("rectangle", settings.bar_poissons_ratio)
    elif settings.beam_theory == "euler_bernoulli":
        k_pin = k_bar = math.nan
    else:
        raise InputError(f"unknown beam_theory {settings.beam_theory!r}")
    return {
        "pin": (e_pin, g_pin, pin.area, pin.iy, pin.iz, pin.j, k_pin),
        "bar": (e_bar, g_bar, bar.area, bar.iy, bar.iz, bar.j, k_bar),
    }


def _frame_stiffness(settings: FixatorSettings, xyz: NDArray[np.float64],
                     pin_elements: NDArray[np.int64], bar_elements: NDArray[np.int64]
                     ) -> NDArray[np.float64]:
    """The assembled (dense, symmetric) stiffness of the frame: pin elements, then bar elements;
    6 DOFs per node in node order."""
    props = _frame_properties(settings)
    blocks = []
    for name, els, up in (
        ("pin", pin_elements, (0.0, 0.0, 1.0)),
        ("bar", bar_elements, (1.0, 0.0, 0.0)),
    ):
        if len(els) == 0:
            continue
        e, g, a, iy, iz, j, kappa = props[name]
        blocks.append(
            beam_element_stiffness(
                xyz[els[:, 0]],
                xyz[els[:, 1]],
                e,
                g,
                a,
                iy,
                iz,
                j,
                up,
                shear_coefficient=None if math.isnan(kappa) else kappa,
            ).reshape(-1, 12, 12)
        )
    ke = np.concatenate(blocks)
    elements = np.vstack([pin_elements, bar_elements]).astype(np.int64)
    n_dof = 6 * xyz.shape[0]
    dofs = (6 * elements[:, :, None] + np.arange(6)).reshape(-1, 12)
    K = np.zeros((n_dof, n_dof))
    np.add.at(K, (dofs[:, :, None], dofs[:, None, :]), ke)
    return 0.5 * (K + K.T)


def build_fixator_frame(
    settings: FixatorSettings,
    offset_mm: float,
    pin_z_mm: Sequence[float] | None,
    attach_x_mm: float,
) -> FixatorFrame:
    """Assemble the unilateral fixator frame and condense it onto the pin attachment nodes.

    Parameters
    ----------
    settings : FixatorSettings
        Pin and bar sections and materials, ``elements_per_pin`` and ``beam_theory``.
    offset_mm : float
        Free bending length of every pin, from its attachment node to the bar axis [paper].
    pin_z_mm : sequence of float or None
        Axial (z) position of each pin; ``None`` uses :func:`pin_axial_positions`. The order is
        kept: attachment node ``i`` belongs to ``pin_z_mm[i]``.
    attach_x_mm : float
        x of the attachment nodes (the bone axis is x = y = 0), e.g. the periosteal radius.

    Returns
    -------
    FixatorFrame

    Notes
    -----
    Pins run along +x (local ``y'`` = global z); the bar runs along +z with local
    ``y'`` = global x, so its in-plane bending uses ``bar_height·bar_width³/12``. Condensation:
    ``K_c = K_mm − K_ms K_ss⁻¹ K_sm`` with ``m`` the attachment DOFs; ``K_ss`` is positive
    definite because every pin is clamped at its attachment node once those are held.
    """
    offset = require_positive("offset_mm", offset_mm)
    attach_x = require_finite("attach_x_mm", attach_x_mm)
    z = np.asarray(pin_axial_positions(settings) if pin_z_mm is None else pin_z_mm, dtype=float)
    if z.ndim != 1 or z.size == 0 or np.any(~np.isfinite(z)):
        raise InputError("pin_z_mm must be a non-empty sequence of finite numbers")
    if np.unique(z).size != z.size:
        raise InputError("pin_z_mm must not contain the same position twice")
    n_el = int(settings.elements_per_pin)
    if n_el < 1:
        raise InputError("elements_per_pin must be >= 1")
    n_pins = z.size

    # nodes: attachments first, then per pin its interior nodes and its outer end
    x_along = attach_x + offset * np.arange(1, n_el + 1) / n_el
    nodes = [np.column_stack([np.full(n_pins, attach_x), np.zeros(n_pins), z])]
    pin_chain = np.empty((n_pins, n_el + 1), dtype=np.int64)
    pin_chain[:, 0] = np.arange(n_pins)
    next_id = n_pins
    for i in range(n_pins):
        nodes.append(np.column_stack([x_along, np.zeros(n_el), np.full(n_el, z[i])]))
        pin_chain[i, 1:] = np.arange(next_id, next_id + n_el)
        next_id += n_el
    xyz = np.vstack(nodes)
    pin_elements = np.column_stack([pin_chain[:, :-1].ravel(), pin_chain[:, 1:].ravel()])
    outer = pin_chain[np.argsort(z), -1]
    bar_elements = np.column_stack([outer[:-1], outer[1:]])
    elements = np.vstack([pin_elements, bar_elements]).astype(np.int64)
    kind = np.array(["pin"] * len(pin_elements) + ["bar"] * len(bar_elements))

    K = _frame_stiffness(settings, xyz, pin_elements, bar_elements)

    nm = 6 * n_pins
    k_mm, k_ms, k_ss = K[:nm, :nm], K[:nm, nm:], K[nm:, nm:]
    factor = scipy.linalg.cho_factor(k_ss)
    recovery = -scipy.linalg.cho_solve(factor, k_ms.T)
    kc = k_mm + k_ms @ recovery
    kc = 0.5 * (kc + kc.T)
    return FixatorFrame(
        nodes=xyz,
        elements=elements,
        element_kind=kind,
        pin_z_mm=z,
        offset_mm=offset,
        attach_x_mm=attach_x,
        stiffness=K,
        condensed_stiffness=kc,
        recovery=recovery,
    )


# --- axial stiffness with rigid fragments ---------------------------------------------------


def rigid_fragment_map(points: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """Map the 6 DOFs of a rigid body at ``reference`` to the 6 DOFs of each point.

    ``u_i = U + Θ × (x_i − X)``, ``θ_i = Θ``. Returns shape ``(6·n, 6)``.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    r = pts - np.asarray(reference, dtype=float)
    n = pts.shape[0]
    t = np.zeros((n, 6, 6))
    t[:, :3, :3] = np.eye(3)
    t[:, 3:, 3:] = np.eye(3)
    # Θ × r = −[r]× Θ
    t[:, 0, 4], t[:, 0, 5] = r[:, 2], -r[:, 1]
    t[:, 1, 3], t[:, 1, 5] = -r[:, 2], r[:, 0]
    t[:, 2, 3], t[:, 2, 4] = r[:, 1], -r[:, 0]
    return t.reshape(6 * n, 6)


def axial_stiffness(
    frame: FixatorFrame,
    motion: FragmentMotion = "guided",
    *,
    split_z_mm: float = 0.0,
) -> float:
    """Axial stiffness (N/mm) of the frame between two rigid bone fragments.

    The pins with ``z < split_z_mm`` sit in one rigid fragment, the others in a second one;
    the fragments are loaded by equal and opposite forces along the bone axis (global z at
    x = y = 0), and ``Kax`` = force / relative axial displacement. Computed from
    :attr:`FixatorFrame.condensed_stiffness` (no hand formula). The gap is empty (no callus).

    Parameters
    ----------
    frame : FixatorFrame
    motion : {"guided", "free"}
        ``"guided"``: each fragment only translates along z; its rotations and lateral
        translations are held (a fixator in a testing machine; the usual reading) [assume].
        ``"free"``: the fragment with ``z < split_z_mm`` is fixed, the other carries only the
        axial force on the bone axis and may rotate and translate laterally (the healing
        model's load case with zero shear forces and moments). Free ≤ guided.
    split_z_mm : float, keyword-only
        z of the osteotomy between the two pin groups.

    Returns
    -------
    float
    """
    z = frame.pin_z_mm
    lower, upper = np.flatnonzero(z < split_z_mm), np.flatnonzero(z > split_z_mm)
    if lower.size == 0 or upper.size == 0 or lower.size + upper.size != z.size:
        raise InputError("each fragment needs at least one pin, and none at split_z_mm")
    pts = frame.attachment_coordinates
    t = np.zeros((6 * frame.n_pins, 12))
    for col, group in ((0, lower), (6, upper)):
        ref = (0.0, 0.0, float(np.mean(z[group])))
        rows = (6 * group[:, None] + np.arange(6)).ravel()
        t[rows, col : col + 6] = rigid_fragment_map(pts[group], ref)
    k_frag = t.T @ frame.condensed_stiffness @ t
    if motion == "guided":
        return float(k_frag[8, 8])
    if motion == "free":
        k_uu = k_frag[6:, 6:]
        compliance = np.linalg.solve(k_uu, np.eye(6)[:, 2])[2]
        return float(1.0 / compliance)
    raise InputError(f"motion must be 'guided' or 'free', got {motion!r}")


def axial_stiffness_curve(
    settings: FixatorSettings,
    offsets_mm: ArrayLike,
    attach_x_mm: float,
    pin_z_mm: Sequence[float] | None = None,
    motion: FragmentMotion | None = None,
) -> NDArray[np.float64]:
    """Kax (N/mm) for each offset (mm); ``motion`` defaults to ``settings.kax_fragment_motion``."""
    mode = settings.kax_fragment_motion if motion is None else motion
    offsets = np.atleast_1d(np.asarray(offsets_mm, dtype=float))
    return np.array(
        [
            axial_stiffness(build_fixator_frame(settings, off, pin_z_mm, attach_x_mm), mode)
            for off in offsets
        ]
    )


def offset_for_axial_stiffness(
    kax_n_per_mm: float,
    settings: FixatorSettings,
    attach_x_mm: float,
    pin_z_mm: Sequence[float] | None = None,
    motion: FragmentMotion | None = None,
) -> float:
    """Pin offset (mm) at which the rigid-fragment frame has the axial stiffness ``kax``.

    Kax falls monotonically with the offset; the root is bracketed by
    ``settings.offset_bounds_mm`` and found with Brent's method to ``settings.kax_rel_tol``.
    This is a beam-theory estimate: a good start or bracket for matching the FE construct.

    Raises
    ------
    InputError
        If ``kax`` is not reachable within ``offset_bounds_mm``.
    """
    target = require_positive("kax_n_per_mm", kax_n_per_mm)
    lo, hi = settings.offset_bounds_mm

    def log_ratio(offset: float) -> float:
        k = axial_stiffness_curve(settings, [offset], attach_x_mm, pin_z_mm, motion)[0]
        return math.log(k / target)

    f_lo, f_hi = log_ratio(lo), log_ratio(hi)
    if f_lo < 0 or f_hi > 0:
        k_hi = target * math.exp(f_lo)
        k_lo = target * math.exp(f_hi)
        raise InputError(
            f"Kax = {target:g} N/mm is outside the range {k_lo:.4g}–{k_hi:.4g} N/mm reachable "
            f"with offsets {lo:g}–{hi:g} mm"
        )
    # Kax ~ offset⁻³: a relative offset tolerance of kax_rel_tol/10 keeps Kax well inside it
    return float(
        scipy.optimize.brentq(log_ratio, lo, hi, xtol=1e-12, rtol=settings.kax_rel_tol / 10.0)
    )
