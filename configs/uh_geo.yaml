# The paper's UH area (configs/uh.yaml, metres) placed on the map for `mcres export`
# (SPEC 11): area.origin is where its local (0, 0) lies (WGS 84; x east, y north), here just
# south-west of the University of Houston campus, Texas.
name: uh_geo
area:
  x: [100, 50, 100, 200, 275, 475, 550, 650, 700, 700, 875, 875, 1075, 1075, 1250, 1250,
      1075, 1075, 875, 875, 700, 700, 650, 475, 475, 420, 330, 275, 275, 100]
  y: [1000, 500, 200, 150, 100, 100, 150, 200, 400, 100, 100, 350, 350, 100, 100, 1000,
      1000, 650, 650, 1000, 1000, 600, 1000, 1000, 350, 300, 300, 350, 1000, 1000]
  origin: {lat: 29.7140, lon: -95.3480}
vehicle:
  min_loiter_radius: 80     # r_min, m
  base_altitude: 80         # h_1, m
  fov_deg: 45
  speed: 20                 # m/s
  max_bank_deg: 30
  max_climb_deg: 15
packing: {levels: 4, leaf_side: paper, keep: overlap}
failures: {model: k_of_n, k: 19}
sweep: {param: failures.k, values: [0, 10, 19, 40, 80]}
run: {trials: 10000, seed: 0}
base: {x: 50, y: 100, heading: 0}   # the fleet's take-off point: home in the exported missions
