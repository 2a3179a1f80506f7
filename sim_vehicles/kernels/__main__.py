"""``python -m sim_vehicles.kernels``: compile (or load from the cache) every world kernel."""

from sim_vehicles.kernels import compile_all

compile_all()
