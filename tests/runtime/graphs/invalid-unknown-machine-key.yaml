name: x
machines:
  robot: {listen: [tcp/0.0.0.0:7447]}
  gpu: {lisen: [tcp/0.0.0.0:7448]}
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:4:9: machines.gpu.lisen: unknown key 'lisen' (allowed: access_control, connect, description, listen, tls)
