# A planner's first design question about a sortie: how does survival change with the
# UAVs' MTBF? uh_sortie.yaml's 4-hour sortie of the paper's UH area at five MTBFs: each
# sweep point is a Monte Carlo of sorties on the same trial keys (summary.json's
# mission.sweep.points, the report's "Sorties against mission.mtbf_s" figure). Untimed and
# 512 sorties per point so that it runs in well under a minute; raise run.trials (or pass
# --trials) for tighter intervals.
#
# The paper's UH area over a 4-hour sortie (SPEC 8): UAVs fail one after another at
# exponential lifetimes, and the rules run again at every failure on the fleet as it then
# stands. The paper's fleet of 153 keeps full coverage until most of it is gone, so the first
# loss of full coverage is a real question only at an MTBF near the sortie's length: at
# 4,000 s about 148 of the 153 UAVs fail within the 4 hours.
name: uh_sortie_mtbf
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
# Transits are instantaneous in sorties (a mover covers its new cell at once); the plain
# run's transit times would only time an empty t = 0 batch here.
transitions: {enabled: false}
sweep: {param: mission.mtbf_s, values: [2000, 3000, 4000, 6000, 8000]}
run: {trials: 512, seed: 0}
