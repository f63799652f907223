# The paper's UH area with its failures learnt over radio links (SPEC 9): detection after
# 3 missed 1 s heartbeats, 0.2 s per relay hop, and a sweep of the radio range from below
# the paper's bound sqrt(2) r_L = 905 m (r_L = 640 m) to above it.
name: uh_radio
area:
  x: [100, 50, 100, 200, 275, 475, 550, 650, 700, 700, 875, 875, 1075, 1075, 1250, 1250,
      1075, 1075, 875, 875, 700, 700, 650, 475, 475, 420, 330, 275, 275, 100]
  y: [1000, 500, 200, 150, 100, 100, 150, 200, 400, 100, 100, 350, 350, 100, 100, 1000,
      1000, 650, 650, 1000, 1000, 600, 1000, 1000, 350, 300, 300, 350, 1000, 1000]
vehicle:
  min_loiter_radius: 80     # r_min, m
  base_altitude: 80         # h_1, m
  fov_deg: 45
  speed: 20                 # m/s
  max_bank_deg: 30
  max_climb_deg: 15
packing: {levels: 4, leaf_side: paper, keep: overlap}
failures: {model: k_of_n, k: 19}
comms:
  range_m: 1000           # above the paper's bound
  heartbeat_s: 1.0
  timeout_beats: 3        # detection 3 s after a failure
  hop_latency_s: 0.2
# One point per radio range (leaf side 80 m, diagonal 113 m), each with its radio estimates.
sweep: {param: comms.range_m, values: [60, 100, 150, 300, 600, 910, 1200]}
run: {trials: 2000, seed: 0}
# The CI gate over radio links: at 1000 m every failure is heard and every mover reached.
expect:
  - {metric: undetected_rate, op: "<=", value: 0.01}
  - {metric: unreached_rate, op: "<=", value: 0.01}
