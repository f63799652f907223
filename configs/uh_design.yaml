# Design space over the paper's UH area (issue 18): which loiter radius and how many altitude
# levels, at the paper's 19 losses. Every point re-packs the area; its fleet size, cells per
# level and leaf side are in summary.json (`design`) and in the report's design table.
name: uh_design
area:
  x: [100, 50, 100, 200, 275, 475, 550, 650, 700, 700, 875, 875, 1075, 1075, 1250, 1250,
      1075, 1075, 875, 875, 700, 700, 650, 475, 475, 420, 330, 275, 275, 100]
  y: [1000, 500, 200, 150, 100, 100, 150, 200, 400, 100, 100, 350, 350, 100, 100, 1000,
      1000, 650, 650, 1000, 1000, 600, 1000, 1000, 350, 300, 300, 350, 1000, 1000]
vehicle:
  min_loiter_radius: 80     # r_min, m (the headline; the sweep varies it)
  # h_1 = 120 m: a 45-degree camera then sees the whole level-1 cell up to r_min = 120 m
  # (footprint h_1 tan 45 >= r_min: no blind hole at the cell centre).
  base_altitude: 120
  fov_deg: 45
  speed: 20                 # m/s: turn radius 70.7 m, so r_min >= 71 m
  max_bank_deg: 30
  max_climb_deg: 15
packing: {levels: 4, leaf_side: paper, keep: overlap}
failures: {model: k_of_n, k: 19}
sweep:
  - {param: vehicle.min_loiter_radius, values: [80, 100, 120]}
  - {param: packing.levels, values: [2, 3, 4]}
run: {trials: 2000, seed: 0}
