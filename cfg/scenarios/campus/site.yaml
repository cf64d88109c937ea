# A simulated campus: 300 m x 300 m of roads between nine blocks, eight buildings of
# 20-60 m (4.5-20 m high), fourteen anchors 3-8 m up, thirteen on the buildings' walls
# and one on a lamp post, each heard within its radius (the link budget: 110 m for a low
# antenna, 120 m, 140 m for one 6 m up or higher) and not through the buildings (the
# first path bent round an edge or over a roof: up to 8 m of NLoS near their edges,
# nothing behind them). A vehicle on the roads at 2-7 m/s with wheel odometry hears 3-4
# anchors at a time (a median of 4 per message over the runs), anchors appearing and
# disappearing as it drives, as on a real campus (issue 33). Read by
# src/uwb_novelty_ekf/simulator.py (the range model's terms are explained there, the
# buildings' in buildings.py, the routes in trajectories.py).
name: campus_sim
world_frame: map
tag_height: 1.50               # m, tag on the vehicle's roof
walls: []                      # outdoors: the buildings block, their walls' reflections are not modelled
wall_reflection: 0.0
floor_reflection: 0.30
area: [0.0, 0.0, 300.0, 300.0]
robot: {max_speed: 8.0, max_accel: 1.5, max_lateral_accel: 2.0}
# Roads (centre lines, for reading the routes): x = 15, 105, 195, 285 and y = 15, 105,
# 195, 285 m; every building keeps 10 m or more from them.
buildings:
  - {name: library,  material: building, shape: box, center: [60.0, 60.0],   size: [50.0, 35.0], height: 15.0}
  - {name: lab_a,    material: building, shape: box, center: [150.0, 58.0],  size: [40.0, 40.0], height: 12.0}
  - {name: hall,     material: building, shape: box, center: [240.0, 62.0],  size: [55.0, 30.0], height: 18.0}
  - {name: gym,      material: building, shape: box, center: [58.0, 150.0],  size: [45.0, 55.0], height: 10.0}
  - {name: pavilion, material: building, shape: box, center: [150.0, 150.0], size: [30.0, 20.0], height: 4.5}
  - {name: lab_b,    material: building, shape: box, center: [242.0, 150.0], size: [35.0, 50.0], height: 14.0}
  - {name: dorm_1,   material: building, shape: box, center: [55.0, 240.0],  size: [30.0, 55.0], height: 20.0}
  - {name: dorm_2,   material: building, shape: box, center: [150.0, 242.0], size: [55.0, 25.0], height: 16.0}
anchors:
  - {id: "C0",  position: [50.0, 42.0, 6.0],    radius: 140.0, bias: 0.25, scale: 0.012}
  - {id: "C1",  position: [85.5, 70.0, 5.0],    bias: -0.15, scale: 0.020}
  - {id: "C2",  position: [129.5, 50.0, 4.0],   radius: 110.0, bias: 0.10, scale: 0.008}
  - {id: "C3",  position: [160.0, 78.5, 7.5],   radius: 140.0, bias: 0.35, scale: 0.015}
  - {id: "C4",  position: [255.0, 46.5, 8.0],   radius: 140.0, bias: -0.05, scale: 0.025}
  - {id: "C5",  position: [220.0, 77.5, 3.5],   radius: 110.0, bias: 0.20, scale: 0.010}
  - {id: "C6",  position: [35.0, 135.0, 5.5],   bias: 0.05, scale: 0.018}
  - {id: "C7",  position: [70.0, 178.0, 4.5],   bias: -0.25, scale: 0.006}
  - {id: "C8",  position: [145.0, 160.5, 3.0],  radius: 110.0, bias: 0.15, scale: 0.022}
  - {id: "C9",  position: [260.0, 140.0, 6.5],  radius: 140.0, bias: 0.30, scale: 0.014}
  - {id: "C10", position: [224.0, 165.0, 5.0],  bias: -0.10, scale: 0.009}
  - {id: "C11", position: [50.0, 268.0, 7.0],   radius: 140.0, bias: 0.40, scale: 0.017}
  - {id: "C12", position: [178.0, 240.0, 6.0],  radius: 140.0, bias: 0.00, scale: 0.011}
  - {id: "C13", position: [240.0, 250.0, 4.0],  radius: 110.0, bias: 0.20, scale: 0.019}
# Written into the site's configuration (simulate --config-output) as a user of this site
# sets it: ranges of up to 150 m and more (bias, NLoS), above the filter's 100 m default.
configuration: {max_range: 200.0}
anchor_sets:
  14: ["C0", "C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9", "C10", "C11", "C12", "C13"]
range_model:
  rate: 10.0                   # Hz, ranging epochs: every anchor heard in one message
  hearing_radius: 120.0        # m, an anchor's `radius` overrides it (a low antenna hears
                               # less far: the ground fills more of its Fresnel zone)
  los_sigma: 0.25              # m, white range noise
  pulse_width: 0.30            # m
  outlier_rate: 0.003          # per range
  outlier_range: [2.0, 20.0]   # m, added by a gross outlier
  ground_truth_rate: 50.0      # Hz
materials:
  building: {excess: building, max_detour: 8.0, sigma: 0.40, tail_mean: 1.5, tail_prob: 0.20, missing: 0.10}
  metal:    {excess: metal, eps_r: 1.0, sigma: 1.0, tail_mean: 2.0, tail_prob: 0.50, missing: 0.10}
# The large site's vehicle odometry (cfg/scenarios/large_site/site.yaml): the same model
# and errors, the vehicle's own in every run.
odometry:
  vehicle_seed: 77
  rate: 50.0
  wheelbase: 1.20
  wheel_radius_sigma: 0.01
  wheel_ratio_sigma: 0.002
  wheelbase_sigma: 0.01
  wheel_noise: 0.01
  slip_rate: 0.05
  slip_duration: [0.3, 1.0]
  slip_loss: [0.02, 0.08]
