"""The world's kernels, compiled (numba, compiled once, cached on disk): the sensing, the reward and
the motion of ``World.step``, the scripted attacker and the autopilots' bulk intake.

Each kernel here is the compiled form of a readable reference of the same name and signature in
the module that owns the model (``sim_vehicles.compiled``: ``CUAS_KERNELS=0`` runs the references):

- ``sensors``: ``sensor_state``, ``count_pairs``, ``detect_pairs``, ``place``;
- ``reward``: ``track_distances``, ``reward``;
- ``motion``: ``sanitize``, ``move_allies``, ``move_enemies``;
- ``attacker``: ``attacker``;
- ``onepass``: ``step_actions``, ``step_motion`` (``World.step`` in two passes: the loops above fused);
- ``intake``: ``apply_setpoints``, ``apply_commands``.

The arithmetic is the references', in the same order (no ``fastmath``: no fused multiply-add, no
reassociation), so the results are the same bits (``tests/sim_vehicles/test_kernels.py`` and
``test_world_kernels.py``). What numpy computes differently from libm stays numpy's and is an
input (the reward's ``tanh``, the moving angles' and headings' cosines and sines: ``TickInputs``,
``Boresight``), and so do the random draws, so the world's random stream is unchanged; a row of
the reward is summed as numpy sums it (pairwise, ``_pairwise_sum``). Every sensor is tried
against every target (in ``overloaded`` ~155 sensors x 150 targets): ``count_pairs`` counts the
detection draws and ``detect_pairs`` walks the pairs again with them, without the ~23,000-row
arrays of the array code in between.

The arguments and results are the references' NamedTuples (``sim_vehicles.state`` and the
modules above), but they cross into numba as plain tuples: numba types a NamedTuple argument by
its class and field names at every call (~0.1 us a field; ~10 us a tick of 5 allies) and boxes a
NamedTuple result by unpickling its class, a plain tuple by its values alone. So each kernel of
the package passes ``tuple(x)`` to its loop, the loop takes the names back (``Allies(*allies)``)
and returns a plain tuple in its result's field order, and the kernel names it
(``tuple.__new__(Reward, values)``). The field order is thus part of the compiled code: each file
of the package checks at import that the fields are those its loops were written for
(``layout``). Every array crossing into numba costs its unboxing (~0.1 us), so a kernel takes what
its loops read: ``step_actions`` computes the attacker's command too (the allies and enemies
cross once), ``place`` takes the targets' positions, not the whole scene.

The loops are in ``tick`` (all that ``World.step`` fuses: numba's cache keys on a loop's own file),
``pairs`` and ``autopilots``. ``python -m sim_vehicles.kernels`` compiles them (``make kernels`` does).
"""

from __future__ import annotations

import numpy as np

from sim_vehicles.attacker import AttackPlan
from sim_vehicles.intake import CommandRows, CommandRule, CommandTargets, SetpointRows, Setpoints
from sim_vehicles.kernels.autopilots import apply_commands, apply_setpoints
from sim_vehicles.kernels.pairs import count_pairs, detect_pairs, place
from sim_vehicles.kernels.tick import (
    _pairwise_sum,
    attacker,
    move_allies,
    move_enemies,
    reward,
    sanitize,
    sensor_state,
    step_actions,
    step_motion,
    track_distances,
)
from sim_vehicles.sensors import Boresight, Coverage, Readout, SensorState
from sim_vehicles.state import Actions, Allies, Enemies, GroundRadars, ModelParams, TickInputs

__all__ = [
    "apply_commands",
    "apply_setpoints",
    "attacker",
    "compile_all",
    "count_pairs",
    "detect_pairs",
    "move_allies",
    "move_enemies",
    "place",
    "reward",
    "sanitize",
    "sensor_state",
    "step_actions",
    "step_motion",
    "track_distances",
    "_pairwise_sum",
]


def compile_all() -> None:
    """Compile (or load from the cache) the kernels with the argument types the world uses."""
    f1, f2, b1, i1 = np.zeros(2), np.zeros((2, 2)), np.ones(2, dtype=bool), np.zeros(2, dtype=np.int64)
    b2 = np.ones((2, 2), dtype=bool)
    allies = Allies(f2, f1, f1, b1, f2, b1, b1)
    enemies = Enemies(f2, i1, b1, f2, b1, f1, i1, i1, b1)
    radars = GroundRadars(f2, f1)
    params = ModelParams(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, f1, 1.0)
    scene = SensorState(f2, f1, b1, f2, b1)
    coverage = Coverage(f1, f1, f1, b2)
    count_pairs(scene, coverage)
    pairs = detect_pairs(scene, Boresight(f1, f1), coverage, f1)
    place(f2, pairs, Readout(i1, i1, 1, 1.0, 1.0, 1.0), f2)
    sensor_state(radars, allies, enemies, 1)
    apply_setpoints(SetpointRows(i1, i1, i1, i1, f1, f1, f1), Setpoints(i1, i1, f1, f1, f1, f1), 4, 0.0)
    u8 = np.zeros(2, dtype=np.uint8)
    apply_commands(CommandRows(i1, i1, f1, i1), CommandTargets(i1, f1, b1, u8), CommandRule(1, 30, -np.inf, np.inf))
    apply_commands(
        CommandRows(i1, i1, f1, i1[:0]), CommandTargets(i1, f1, b1[:0], u8[:0]), CommandRule(0, 0, -1.0, 1.0)
    )
    d2 = track_distances(f2, f2, 1.0)
    inputs = TickInputs(d2, f1, f1, f1, i1, f2.copy(), True, 1)
    plan = AttackPlan(f1, 1.0, 1.0, 1.0, 0.5, 60.0)
    attacker(enemies, allies, 1, plan)
    for flag in (b1, f1):  # the actions of the policies and of the wire
        sanitize(Actions(f1, f1, f1, f1, flag, flag, flag, flag, flag, f1))
        terms = step_actions(
            Actions(f1, f1, f1, f1, flag, flag, flag, flag, flag, f1), allies, enemies, 1, plan, params
        )
    act = terms.actions  # World.step's general path and its one-pass path
    reward(allies, enemies, act, inputs, params)
    move_allies(allies, act, inputs, params)
    move_enemies(enemies, inputs, params)
    step_motion(allies, enemies, radars, act, inputs, params)
