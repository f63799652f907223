# A 20 km region with two lakes at r_min = 80 m: about 50,000 UAVs over 16 x 14 root squares,
# for throughput and memory at scale (issue 6).
name: large
area:
  x: [0, 20000, 20400, 19000, 20000, 9000, 0, -300]
  y: [0, -200, 8000, 12000, 16600, 17000, 16000, 7000]
  holes:
    - x: [4000, 6500, 7000, 5200, 3800]
      y: [4000, 3800, 6000, 7400, 6200]
    - x: [12000, 15000, 15500, 13000]
      y: [9000, 9200, 11800, 12500]
vehicle: {min_loiter_radius: 80, base_altitude: 80, fov_deg: 45, speed: 20,
          max_bank_deg: 30, max_climb_deg: 15}
packing: {levels: 4, leaf_side: paper, keep: overlap}
failures: {model: fraction, f: 0.05}
sweep: {param: failures.f, values: [0.01, 0.05, 0.1, 0.2]}
run: {trials: 2000, seed: 0, memory_mb: 512}
