"""The paper's analyses on top of :func:`ratheal.surrogate.predict`: sensitivity, the heal map,
the comparison with measured curves, and their figures (this file imports nothing)."""
