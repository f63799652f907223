# A made-up campus: an L-shaped site with a pond (no-deployment hole), spanning 2 x 2 root
# squares, so the forest and cross-root lending are exercised.
name: campus
area:
  x: [0, 1500, 1500, 700, 700, 0]
  y: [0, 0, 500, 500, 1000, 1000]
  holes:
    - x: [200, 450, 450, 300, 200]
      y: [550, 550, 800, 850, 750]
vehicle:
  min_loiter_radius: 60
  base_altitude: 60
  fov_deg: 45
  speed: 18
  max_bank_deg: 30
  max_climb_deg: 12
packing: {levels: 4, leaf_side: paper, keep: overlap}
failures: {model: iid, p: 0.1}
sweep: {param: failures.p, values: [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5]}
run: {trials: 10000, seed: 1}
