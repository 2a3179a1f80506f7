# The decoy family: the decoy attack of the paper (Figs. 6-7) drawn anew every trial from its
# seed: 1-3 decoys on one side of the area loiter at 250-450 m and flee from any ally within
# 200-300 m at 8-9.5 m/s (the allies fly 10 m/s); 1-2 real threats (payload 2-3, pre-programmed)
# come from around the opposite side, 1100-1800 m out, at 4-7 m/s, launched up to 2 minutes late.
# Training and evaluation draw from the same family on disjoint seeds; the shipped `decoy` is one
# fixed member of it (two decoys, one threat), kept for the demo.
description: 5 allies vs 2-5 enemies; decoys near the area draw the closest-enemy tactic away from the real threats
allies:
  count: [5, 5]
  spawn_radius_m: [0.0, 150.0]
enemies:
  gcs_controlled_prob: 0.0
  plan: decoy-family
  family:
    decoys: [1, 3]
    threats: [1, 2]
    decoy_spread_rad: [0.0, 2.0]
    standoff_m: [250.0, 450.0]
    decoy_gap_m: [150.0, 300.0]
    evade_range_m: [200.0, 300.0]
    decoy_speed_m_s: [8.0, 9.5]
    decoy_payload: [0, 1]
    threat_offset_rad: [-1.2, 1.2]
    threat_distance_m: [1100.0, 1800.0]
    threat_speed_m_s: [4.0, 7.0]
    threat_delay_s: [0.0, 120.0]
    threat_payload: [2, 3]
params:
  # the decoys' GCS (1000 m out on their side) reaches 1500 m: a decoy chased away from the area
  # leaves its range (and is lost) before it reaches the edge of the world
  r_egcs_m: 1500.0
