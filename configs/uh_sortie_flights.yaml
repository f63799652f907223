# uh_sortie.yaml with transit times (SPEC 8 "Flights"): every mover flies its Dubins
# airplane path and a cell counts as covered only once its UAV has arrived, so coverage
# and QoC over time include the flights and each event gets a recovery time. The plan, the
# survival curve and the loss times are uh_sortie.yaml's (flights do not change the rules).
#
# The paper's UH area over a 4-hour sortie (SPEC 8): UAVs fail one after another at
# exponential lifetimes, and the rules run again at every failure on the fleet as it then
# stands. The paper's fleet of 153 keeps full coverage until most of it is gone, so the first
# loss of full coverage is a real question only at an MTBF near the sortie's length: at
# 4,000 s about 148 of the 153 UAVs fail within the 4 hours.
name: uh_sortie_flights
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
mission: {duration_s: 14400, mtbf_s: 4000}
# The class tables of every move a sortie can need (247 classes x 360 x 360 arrivals for
# UH) are built on the first run (about two minutes on two cores) and cached.
transitions: {enabled: true}
run: {trials: 2048, seed: 0}
