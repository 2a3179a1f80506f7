# The study's training distribution (docs/RESULTS.md): the paper's random configurations made
# harder on the levers that the drone layer meets, calibrated (bench/pilot.py) so that the
# analytical interceptor with the closest-enemy tactic wins about 70 % of the trials: faster
# enemies (5-8 m/s against the allies' 10 m/s), every sensor's detection probability 0.8 (Table I:
# 0.95), and a ground radar that slews at 0.05 rad/s (Table I: 0.2), so it revisits less often.
description: the study's training distribution (faster enemies, degraded sensing)
allies:
  count: [3, 6]
  spawn_radius_m: [0.0, 300.0]
enemies:
  count: [1, 5]
  spawn_distance_m: [1500.0, 2500.0]
  speed_m_s: [5.0, 8.0]
  payload_probs: [0.1, 0.2, 0.3, 0.4]
  gcs_controlled_prob: 0.5
  plan: direct
params:
  pr_gr: 0.8
  pr_dr: 0.8
  pr_eo: 0.8
  pr_rf: 0.8
  v_gr_max_rad_s: 0.05
