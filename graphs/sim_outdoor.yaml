# The ATLAS mission in a simulated park: "find the parking lot" (the paper's Outdoor 3).
#   atlas-flow mission graphs/sim_outdoor.yaml
#   atlas-flow mission graphs/sim_outdoor.yaml --task "find a bench"      (another task)
# World: the full 180 × 120 m riverside park, seed 1. The robot starts on the pavement in front
# of a building; the nearest parking lot lies across the main road, 27 m away by the shortest
# path (`atlas-flow sim-tasks --kind outdoor --seed 1`). Outdoor submaps are 5 m (paper), and a
# task may take ten sim minutes. Other seeds: --set mission.seed=N --set sim.seed=N.
name: sim-outdoor
network: {mode: peer, listen: [tcp/127.0.0.1:7451]}
clock: {mode: sim, source: sim/clock}
stop_grace_s: 5.0
record:
  path: runs/{run}/mission.mcap
  profile: full      # full: what `atlas-flow replay --replace sim --deterministic` needs; light: decisions only
  topics: [sim/*, external/*, "*/_trace", "*/_stats", encoder/task_embedding, mission/*, judge/verdict, global_planner/*,
           local_planner/trajectory, local_planner/cmd_vel, driver/cmd_vel, mapper/map_stats, clusterer/region_graph]
  light: ["*/_stats", sim/odom, sim/collisions, mission/*, judge/verdict, global_planner/*, local_planner/trajectory,
          driver/cmd_vel, mapper/map_stats, clusterer/region_graph]

nodes:
  - id: mission
    operator: operators.mission.operator:MissionMonitor
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # resumes its task from <run dir>/mission-checkpoint.json
    params:
      world: outdoor
      seed: 1
      scale: 1.0
      tasks: ["find the parking lot"]
      timeout_s: 1200
    inputs:
      odom: sim/odom
      collisions: sim/collisions
      verdict: {source: judge/verdict, queue: {policy: fifo, size: 8}, feedback: true}
      map_stats: mapper/map_stats
      set_task: {source: external/task, latched: true}
      region_graph: {source: clusterer/region_graph, latched: true}   # for map_sp_m (scoring)
      tick: timer/hz/1
    ends_graph: true
    required: true

  - id: sim
    operator: operators.sim.operator:Sim
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # resumes sim time and the robot from <run dir>/sim-checkpoint.json
    params:
      world: outdoor
      seed: 1
      scale: 1.0
      camera_hz: 5
      tick_hz: 20
      real_time_factor: 1.0         # real time at most; slower while the mapper cannot keep up (pace_lead_s)
      pace_lead_s: 2.0              # wait for the mapper: sim time slows down on a loaded machine
      drift: true                   # VIO-like odometry, loop closures on revisits (operators/sim/odometry.py)
      stereo_depth: true            # noise ~ range^2, holes on low texture and edges (operators/sim/depth_noise.py)
    inputs:
      cmd_vel: {source: driver/cmd_vel, feedback: true}
      pace: {source: mapper/map_stats, feedback: true}
    required: true

  - id: encoder
    operator: operators.encoder.operator:FeatureEncoder
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # a crash costs a fraction of a second
    params: {backend: learned}
    inputs:
      rgbd: sim/rgbd
      task: {source: mission/task, latched: true}

  - id: mapper
    operator: operators.mapper.operator:Mapper
    params: {width: 160, height: 120, submap_radius: 5.0}
    inputs:
      rgbd: {source: sim/rgbd, queue: {policy: fifo, size: 8}}
      features: {source: encoder/features, queue: {policy: fifo, size: 8}}
      task: {source: encoder/task_embedding, latched: true}
      pose_correction: {source: sim/pose_correction, queue: {policy: fifo, size: 8}}
      tick: timer/hz/1
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # resumes its map from <run dir>/mapper-checkpoint

  - id: clusterer
    operator: operators.clusterer.operator:Clusterer
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # a crash costs a fraction of a second
    params: {adjacency_distance: 10.0, class_cap: 0.76}   # a street read as the parking lot is a road (clusterer/operator.py)
    inputs:
      submap_summary: {source: mapper/submap_summary, queue: {policy: fifo, size: 64}}
      task: {source: encoder/task_embedding, latched: true}
      local_map: mapper/local_map

  - id: global_planner
    operator: operators.planner.global_operator:GlobalPlanner
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # a crash costs a fraction of a second
    params: {adjacency_m: 10.0, budget_m: 120.0, distance_scale_m: 40.0,
             blocked_radius_m: 0.5}           # a gap the robot stood at until it gave up is routed round
    inputs:
      region_graph: {source: clusterer/region_graph, latched: true}
      odom: sim/odom
      coverage: mapper/coverage
      local_relevance: clusterer/local_relevance
      verdict: {source: judge/verdict, queue: {policy: fifo, size: 16}}   # what the judge saw hot beyond its range
      task: {source: encoder/task_embedding, latched: true}
      tick: timer/ms/5000

  - id: local_planner
    operator: operators.planner.local_operator:LocalPlanner
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # a crash costs a fraction of a second
    # outdoors no passage is as narrow as a door: r0 = 0.15 keeps Gaussians 0.64 m from the
    # robot's centre (0.34 m beyond its footprint), so a gap in a hedge is not taken for a way
    params: {r0: 0.15}
    inputs:
      rgbd: {source: sim/rgbd, queue: {policy: latest, size: 1}}   # depth guard: what the map misses
      local_goal: global_planner/local_goal
      odom: sim/odom
      local_map: mapper/local_map
      coverage: mapper/coverage
      tick: timer/hz/2

  - id: driver
    operator: operators.driver.operator:Driver
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # a crash costs a fraction of a second
    inputs:
      cmd_in: local_planner/cmd_vel
      estop: external/estop
      tick: timer/hz/20

  - id: judge
    operator: operators.judge.operator:Judge
    restart: {policy: on-failure, max: 5, backoff_s: 0.2}   # a crash costs a fraction of a second
    params: {ground_memory: true}   # standing on ground seen hot: a parking lot is never in the camera's range
    inputs:
      rgbd: {source: sim/rgbd, queue: {policy: fifo, size: 4}}
      features: {source: encoder/features, queue: {policy: fifo, size: 4}}
      task: {source: encoder/task_embedding, latched: true}
      plan: {source: global_planner/reference_path, latched: true}   # a yes only at or near a target

  - id: viewer
    operator: operators.viewer.operator:Viewer
    params: {image_every: 2}
    inputs:
      rgbd: sim/rgbd
      odom: sim/odom
      local_map: mapper/local_map
      region_graph: {source: clusterer/region_graph, latched: true}
      reference_path: global_planner/reference_path
      trajectory: local_planner/trajectory
      verdict: judge/verdict
      local_relevance: clusterer/local_relevance
      features: encoder/features
      task: {source: encoder/task_embedding, latched: true}
      coverage: mapper/coverage
      summary: {source: mission/summary, latched: true}
