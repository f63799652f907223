# A made-up campus on the map (SPEC 11): its outline and a lake (a no-deployment hole) drawn
# in longitude / latitude in configs/campus.geojson (as QGIS or geojson.io would save them),
# projected to the UTM zone of its centroid (EPSG:32631). `mcres export` writes its missions.
name: campus_geo
area: {geojson: campus.geojson}
vehicle:
  min_loiter_radius: 60
  base_altitude: 60
  fov_deg: 45
  speed: 18
  max_bank_deg: 30
  max_climb_deg: 12
packing: {levels: 4, leaf_side: paper, keep: overlap}
failures: {model: iid, p: 0.1}
sweep: {param: failures.p, values: [0.0, 0.05, 0.1, 0.2, 0.3]}
run: {trials: 10000, seed: 1}
base: {lat: 52.2039, lon: 0.1141, heading: 0}   # the take-off field west of the site: home
