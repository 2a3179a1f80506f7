"""``python -m estimator.kernels``: compile (or load from the cache) every kernel of the tracker."""

from estimator.kernels.warm import compile_all

compile_all()
