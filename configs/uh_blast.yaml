# The paper's UH area under clustered blasts: centres uniform over the area, every UAV whose
# loiter centre is within the radius of one fails with probability p_inside.
name: uh_blast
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
failures: {model: cluster, count: 2, radius: 150, p_inside: 0.9}
sweep:
  param: failures.radius
  values: [50, 100, 150, 200, 250, 300, 400]
run: {trials: 10000, seed: 0}
