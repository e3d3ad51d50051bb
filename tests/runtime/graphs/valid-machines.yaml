# Two machines: each runs `atlas-flow run valid-machines.yaml --machine NAME`.
name: twobox
network: {mode: peer, listen: [tcp/127.0.0.1:7611]}
machines:
  robot: {listen: ["tcp/0.0.0.0:7612"], description: the robot}
  gpu: {connect: ["tcp/10.0.0.2:7612"], listen: ["tcp/0.0.0.0:7613"]}
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    machine: robot
    inputs: {tick: timer/hz/10}
  - id: double
    operator: atlas_flow.examples:Scale
    machine: gpu
    inputs: {x: counter/value}
  - id: sink
    operator: atlas_flow.examples:Collect
    inputs: {x: double/y}
