# Pre-built map, run 1 of 2 (the paper's Outdoor 1): tele-operate the robot from its start to the
# entrance of the pier and save the map it built on the way.
#   atlas-flow run graphs/sim_pier_build.yaml          (ends on arrival; the map is in runs/maps/sim-pier)
#   atlas-flow map info runs/maps/sim-pier
#   atlas-flow mission graphs/sim_pier.yaml            (run 2: load the map and navigate there)
# `teleop` stands in for the person with the joystick: it follows the ground-truth shortest path
# (it may: it is not the robot). No planners and no judge run here, only sensing and mapping.
# World: the full outdoor park, seed 2; the pier entrance is 79 m from the start.
name: sim-pier-build
network: {mode: peer, listen: [tcp/127.0.0.1:7457]}
clock: {mode: sim, source: sim/clock}
stop_grace_s: 120.0                  # the mapper writes the map in its teardown
record:
  path: runs/{run}/build.mcap
  profile: full      # full: replayable with --replace sim; light: poses and map stats only
  topics: [sim/*, external/*, "*/_trace", teleop/cmd_vel, mapper/map_stats]
  light: [sim/odom, sim/collisions, teleop/cmd_vel, mapper/map_stats]

nodes:
  - id: teleop
    operator: operators.mission.teleop:Teleop
    params:
      <<: &world {world: outdoor, seed: 2, scale: 1.0}
      target: navigate to the entrance of the pier
      v_max: 0.8
      wait_ready: true               # set off once the encoder's features flow (the map gets semantics)
    inputs:
      odom: sim/odom
      tick: timer/hz/10
      ready: encoder/features
    ends_graph: true
    required: true

  - id: sim
    operator: operators.sim.operator:Sim
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # resumes sim time and the robot from <run dir>/sim-checkpoint.json
    params:
      <<: *world
      camera_hz: 5
      tick_hz: 20
      real_time_factor: 1.0         # real time at most; slower while the mapper cannot keep up (pace_lead_s)
      pace_lead_s: 2.0              # wait for the mapper: sim time slows down on a loaded machine
      drift: true                   # VIO-like odometry, loop closures on revisits (operators/sim/odometry.py)
      stereo_depth: true            # noise ~ range^2, holes on low texture and edges (operators/sim/depth_noise.py)
      save_places: runs/maps/sim-pier-places.json   # the odometry's places: run 2 relocalises against them
    inputs:
      cmd_vel: {source: driver/cmd_vel, feedback: true}
      pace: {source: mapper/map_stats, feedback: true}
    required: true

  - id: driver
    operator: operators.driver.operator:Driver
    inputs:
      cmd_in: teleop/cmd_vel
      estop: external/estop
      tick: timer/hz/20

  - id: encoder
    operator: operators.encoder.operator:FeatureEncoder
    params: {backend: learned, task: navigate to the entrance of the pier}
    inputs:
      rgbd: sim/rgbd
      task: {source: external/task, latched: true}

  - id: mapper
    operator: operators.mapper.operator:Mapper
    params: {width: 160, height: 120, submap_radius: 5.0,
             save_map_on_exit: runs/maps/sim-pier}
    inputs:
      rgbd: {source: sim/rgbd, queue: {policy: fifo, size: 8}}
      features: {source: encoder/features, queue: {policy: fifo, size: 8}}
      task: {source: encoder/task_embedding, latched: true}
      tick: timer/hz/1
    required: true
