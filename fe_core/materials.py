"""Tissue table and mixture rules (docs/MODEL.md §4): per-element Young's modulus and Poisson's
ratio.

E = E_conn·c_conn³ + E_cart·c_cart³ + E_bone·c_bone³ [lit: Simon et al. 2011, cubic rule] or the
linear rule Σ E_i·c_i [assume]; ν = Σ ν_i·c_i [lit]; c_conn = 1 − c_bone − c_cart.
"""

from __future__ import annotations

import numpy as np

from ratheal.fe_core.settings import MaterialSettings

__all__ = ["mixture_properties", "element_properties", "TISSUE_CODES"]

#: Codes for a pure tissue assigned to an element.
TISSUE_CODES = {"cortical": 0, "woven_bone": 1, "cartilage": 2, "connective": 3}


def mixture_properties(
    c_bone: np.ndarray, c_cart: np.ndarray, materials: MaterialSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Young's modulus (MPa) and Poisson's ratio of healing-tissue mixtures.

    Parameters
    ----------
    c_bone, c_cart : ndarray
        Woven-bone and cartilage concentrations in [0, 1], with c_bone + c_cart ≤ 1.
    materials : MaterialSettings
        Tissue table and the modulus rule ("cubic" or "linear").
    """
    c_bone = np.asarray(c_bone, dtype=float)
    c_cart = np.asarray(c_cart, dtype=float)
    c_conn = 1.0 - c_bone - c_cart
    bone, cart = materials.woven_bone, materials.cartilage
    conn = materials.healing_connective or materials.connective
    power = 3 if materials.modulus_rule == "cubic" else 1
    youngs = (
        conn.youngs_modulus_mpa * c_conn**power
        + cart.youngs_modulus_mpa * c_cart**power
        + bone.youngs_modulus_mpa * c_bone**power
    )
    poisson = (
        conn.poissons_ratio * c_conn + cart.poissons_ratio * c_cart + bone.poissons_ratio * c_bone
    )
    return youngs, poisson


def element_properties(
    tissue: np.ndarray, materials: MaterialSettings
) -> tuple[np.ndarray, np.ndarray]:
    """E (MPa) and ν per element from pure-tissue codes (:data:`TISSUE_CODES`)."""
    table = [materials.cortical, materials.woven_bone, materials.cartilage, materials.connective]
    youngs = np.array([t.youngs_modulus_mpa for t in table])[tissue]
    poisson = np.array([t.poissons_ratio for t in table])[tissue]
    return youngs, poisson
