# The overloaded attack's problem at a small scale: more enemies than drones (about two per drone),
# all inbound from every direction, so the tactics layer must choose which ones to stop first
# (the closest-enemy rule does not). A training scenario of the learned tactics layer
# (`cuas train --layer tactics --mix saturation`), cheap enough to fly hundreds of trials.
description: 3-6 allies vs 6-12 enemies from every direction
allies:
  count: [3, 6]
  spawn_radius_m: [0.0, 400.0]
enemies:
  count: [6, 12]
  spawn_distance_m: [1500.0, 2800.0]
  speed_m_s: [3.0, 6.0]
  gcs_controlled_prob: 0.5
  plan: direct
