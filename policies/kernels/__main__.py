"""``python -m policies.kernels``: compile (or load from the cache) every kernel of the package."""

from policies.kernels import compile_all

compile_all()
