# The overloaded attack of the paper (Fig. 5): 50 allies vs 100 enemies from every direction.
description: 50 allies vs 100 enemies from every direction
allies:
  count: [50, 50]
  spawn_radius_m: [0.0, 400.0]
enemies:
  count: [100, 100]
  spawn_distance_m: [1500.0, 2800.0]
  speed_m_s: [3.0, 6.0]
  gcs_controlled_prob: 0.5
  n_gcs: 4
  plan: direct
