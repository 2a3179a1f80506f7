# The decoy attack of the paper (Figs. 6-7): 5 allies vs 3 enemies. Two decoys, closest to the
# area, loiter just outside it and flee from any ally that comes near, almost as fast as the allies
# (9 vs 10 m/s: a pursuer closes 1 m/s, so catching one takes minutes); the
# real threat, pre-programmed (no RF emission) and dangerous, comes from the opposite side.
description: 5 allies vs 3 enemies; two decoys draw the closest-enemy tactic away from the real threat
allies:
  count: [5, 5]
  spawn_radius_m: [0.0, 150.0]
enemies:
  count: [3, 3]
  speed_m_s: [5.0, 5.0]
  gcs_controlled_prob: 0.0
  spawn_bearing_rad: [-0.3, 0.3]
  plan: decoy
  decoy:
    count: 2
    distance_m: 550.0
    standoff_m: 350.0
    evade_range_m: 250.0
    speed_m_s: 9.0
    payload: 1
    threat_distance_m: 1400.0
    threat_payload: 3
