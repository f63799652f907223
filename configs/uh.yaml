# The paper's UH area (Shriwastav & Song, Table 1) and its 19-loss scenario.
name: uh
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
sweep:
  param: failures.k
  values: [0, 5, 10, 15, 19, 25, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, 130, 140, 150]
run: {trials: 10000, seed: 0}
# The CI gate (mcres check): claims that hold for the paper's 19-loss scenario with margin
# (measured at 10,000 trials, seed 0: success 1.0, QoC mean 0.886, QoC loss p95 0.127, no
# trial above level 2; at k = 100: success 1.0, no trial reaches level 4).
expect:
  - {metric: success_rate, op: ">=", value: 0.99}
  - {metric: qoc_mean, op: ">=", value: 0.85}
  - {metric: qoc_loss_p95, op: "<=", value: 0.15}
  - {metric: coverage_mean, op: ">=", value: 0.999}
  - {metric: top_level_share.3, op: "<=", value: 0.05}
  - {metric: success_rate, op: ">=", value: 0.99, at: 100}
  - {metric: top_level_share.4, op: "<=", value: 0.05, at: 100}
  # transitions (SPEC 6): measured p95 17.9 s at k = 19 (10,000 trials, seed 0)
  - {metric: recovery_time_p95, op: "<=", value: 25}
