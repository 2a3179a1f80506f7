"""``python -m sim_vehicles.protocol.kernels``: compile every kernel of the protocol (``make kernels``)."""

from sim_vehicles.protocol.kernels import compile_all

compile_all()
