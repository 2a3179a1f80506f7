# Random configurations as in the paper's training (Section VII): random counts, positions,
# headings, payloads and control. Table I is the parameter set (params: omitted = defaults).
description: random configurations as in the paper's training
allies:
  count: [3, 6]
  spawn_radius_m: [0.0, 300.0]
enemies:
  count: [1, 5]
  spawn_distance_m: [1500.0, 2500.0]
  speed_m_s: [3.0, 6.0]
  payload_probs: [0.1, 0.2, 0.3, 0.4]
  gcs_controlled_prob: 0.5
  plan: direct
