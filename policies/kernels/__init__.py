"""Compiled twins of the decision stack's and the learner's readable per-tick functions (numba,
compiled once, cached on disk): ``@kernel("policies.kernels:NAME")`` on a readable function
calls ``NAME`` from here, unless ``CUAS_KERNELS=0`` (``sim_vehicles.compiled``).

A training tick calls the tactics, the stack and the buffers a few times each, on a handful of
drones and tracks; as numpy array code each call is a few dozen operations on arrays of 5-15
elements, and their per-call overhead, not the arithmetic, was the cost (about 0.4 ms for a
threat assignment on machine A). These loops do the same arithmetic in the same order as their
readable forms (no ``fastmath``: no reassociation, no fused multiply-add; numpy's error model),
so they give the same numbers, which the tests check bit for bit. Only ``+ - * /``, ``sqrt`` and
comparisons are used, with these exceptions: ``tanh`` stays in numpy (its SIMD version does not
round as libm's does), outside the passes; ``stack_front`` and ``stack_back`` use libm's
``atan2``, ``cos`` and ``sin``, as do ``lead_command`` (``atan2``) and ``route_samples`` (``cos``,
``sin``): numpy's are libm's on x86-64 up to AVX2 (the same bits, which
``tests/policies/test_stack.py`` checks), and its AVX-512 versions differ from them in the last
bits only. ``actor_command`` replaces torch's forward pass, whose bits it cannot reproduce in
every case anyway, so it uses fused multiply-adds, ``exp`` and ``atan2`` (torch's commands to
within 2e-7): acting is not reproduced bit for bit from torch's forward, training's own forward
and backward passes are torch's or ``policies.update_kernel``'s.

The kernels, by the module of their readable form (which has the math):

- ``policies.tracks``: ``index_rows`` (the rows of track ids), ``confirmed_tracks`` (the
  tracker's snapshot as ``TrackRows``);
- ``policies.tactics``: ``intercept_rows``, ``threat_scene`` (the threat-weighted cost matrix; its
  rounds of assignments are ``estimator.kernels.assign_rounds``), ``row_ids``;
- ``policies.experts``: ``lead_command`` (the heuristic interceptor's lead pursuit);
- ``policies.drone``: ``observe_rows``, ``station_rows``, ``rules_fire`` and ``rules_point`` (the
  effectors and the pointing on either side of ``np.arctan2``), ``actor_command``;
- ``policies.supervision``: ``supervised_assignment``, ``supervised_motion``;
- ``policies.stack``: ``target_rows``, ``stack_front`` and ``stack_back`` (``DecisionStack.act``
  on either side of numpy's ``tanh`` of the observation and the AI's and the expert's commands);
- ``policies.samples``: ``transition_rows``;
- ``policies.buffers``: ``ring_add``, ``route_samples``, ``ring_gather``.

They take and give the NamedTuples and record arrays their readable forms do (``TrackRows``,
``DroneRows``, ``StackKnobs``, a buffer's slots, ...), by concern in three files: ``tracks``,
``stack``, ``buffers``. The NamedTuples cross into numba as plain tuples: a twin that takes or
gives them is a Python function that enters its loop (``_NAME``) with ``tuple(x)``, the loop names
them back (``DroneRows(*drones)``) and gives a plain tuple, which the twin names
(``Fire._make``), because numba types a NamedTuple argument in Python, field by field, at every
call, and boxes a NamedTuple result by unpickling its class (a plain tuple of arrays is typed in
its C dispatcher); as the world's kernels do. The field order is thus part of the compiled code,
and each file checks at import the fields its loops were written for (``LAYOUT``). No kernel
calls a kernel of another file: numba's disk cache is keyed on the file of the function alone, so
such a call could stay compiled against an older version of the other file (hence ``_clip`` in
each, as in the codec's and the world's kernels).

``python -m policies.kernels`` compiles them (``make kernels`` does, with the tracker's).
"""

from __future__ import annotations

import numpy as np

from policies.buffers import Advice, Buffer, Rows, Samples
from policies.drone import DroneRows, DroneRules, RuleParams, StationKnobs
from policies.kernels.buffers import ring_add, ring_gather, route_samples
from policies.kernels.stack import (
    actor_command,
    observe_rows,
    rules_fire,
    rules_point,
    stack_back,
    stack_front,
    station_rows,
    supervised_assignment,
    supervised_motion,
    target_rows,
)
from policies.kernels.tracks import (
    confirmed_tracks,
    index_rows,
    intercept_rows,
    lead_command,
    row_ids,
    threat_scene,
    transition_rows,
)
from policies.samples import Decided, NextTick, RewardKnobs
from policies.stack import Choices, StackKnobs
from policies.supervision import MotionLayers
from policies.tactics import ThreatParams
from policies.tracks import TrackerRows, TrackRows

__all__ = [
    "actor_command",
    "confirmed_tracks",
    "index_rows",
    "intercept_rows",
    "lead_command",
    "observe_rows",
    "ring_add",
    "ring_gather",
    "route_samples",
    "row_ids",
    "rules_fire",
    "rules_point",
    "stack_back",
    "stack_front",
    "station_rows",
    "supervised_assignment",
    "supervised_motion",
    "target_rows",
    "threat_scene",
    "transition_rows",
]


def compile_all() -> None:
    """Compile (or load from the cache) every kernel with the argument types the stack and the
    learner give them."""
    n = 3
    f2, i, b, e = np.zeros((n, 2)), np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool), np.zeros(n)
    tracks = TrackRows(
        ids=i.copy(), pos_m=f2.copy(), vel_m_s=f2.copy(), payload=i.copy(), gcs_controlled=b.copy(), pos_std_m=e.copy()
    )
    intercept_rows(f2, f2, 10.0)
    lead_command(f2, f2, 10.0, 1.0)
    index_rows(i, i)
    row_ids(i, i.copy())
    threat_scene(f2, b, tracks, i.copy(), True, ThreatParams().knobs(10.0, (0.0, 0.0), 100.0))
    confirmed_tracks(
        TrackerRows(ids=i, pos_m=f2, vel_m_s=f2, payload=i, gcs_controlled=b, cov=np.zeros((n, 4, 4)), confirmed=b)
    )
    transition_rows(
        Decided(has_target=b, target_id=i, fired=b, rel_m=f2),
        NextTick(functional=b, pos_m=f2, rewards=e, killed_ids=i, neutralized_rose=True),
        tracks,
        RewardKnobs(kind=2, kill_bonus=2.0, v_step_m=10.0, gamma=0.95),
    )

    rules = DroneRules(RuleParams(), 0.5, 1.0, 1.0, 1.0)
    station = StationKnobs(station_m=np.zeros(2), radius_m=300.0, v_max_m_s=10.0, dt_s=1.0)
    drones = DroneRows(pos_m=f2, heading_rad=e, eo_rad=e, ok=b, functional=b)
    layers = MotionLayers(ai=f2.copy(), ai_on=b, expert=f2, expert_on=b, operator=f2, operator_on=b)
    observe_rows(f2, f2, True)
    station_rows(f2, station)
    rules_fire(drones, i, b, tracks, rules.counters(n), rules.knobs)
    rules_point(e, drones, b, rules.knobs)
    supervised_assignment(i, i, i)
    supervised_motion(layers)
    target_rows(b, i, tracks, f2)
    front = stack_front(
        drones,
        Choices(ai_row=i, operator_target_id=i, expert_on=b),
        tracks,
        rules.counters(n),
        StackKnobs(rules=rules.knobs, station=station, obs_velocity=False),
    )
    stack_back(layers, front.targets.pursuers, np.zeros((0, 2)), np.zeros((0, 2)), b, front.obs_rows)
    actor_command(np.zeros((1, 5), dtype=np.float32), np.zeros(18, dtype=np.float32), np.array([5, 3], dtype=np.int64))

    for n_obs in (5, 7):  # a buffer's slots are of a record type per observation size
        o32, a32 = np.zeros((n, n_obs), dtype=np.float32), np.zeros((n, 3), dtype=np.float32)
        r32 = np.zeros(n, np.float32)
        b_h, b_a = Buffer(4, n_obs), Buffer(4, n_obs)
        ring_add(b, Rows(o32, a32, e, e, o32, r32), b_h.slots, 0)
        ring_gather(i[:1] * 0, i[:0], b_h.slots, b_a.slots)
        samples = Samples(obs=o32, act=a32, rew=e, next_obs=o32, done=b, source=i.astype(np.int8))
        advice = Advice(graded=b, command=np.zeros((n, 2)), neg_scale=np.float32(-1.0))
        route_samples(samples, advice, b_h.slots, 0, b_a.slots, 0)
