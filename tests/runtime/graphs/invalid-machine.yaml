name: x
machines:
  robot: {listen: [tcp/0.0.0.0:7447]}
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    machine: gpu
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:7:14: nodes[0].machine: machine 'gpu' is not declared (declared: robot)
