"""ratheal.fe_core — the 3D finite-element healing simulator (Wehner et al. 2014)."""
