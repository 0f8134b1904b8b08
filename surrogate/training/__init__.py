"""Training: the training tables, the scikit-learn estimators, fitting a model and its fidelity.

Imported on first use only (this file imports nothing): it pulls in scikit-learn, SciPy and
pandas, which the query path (:mod:`ratheal.surrogate.query`) never needs.
"""
