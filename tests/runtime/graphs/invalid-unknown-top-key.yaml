name: x
nodez: []
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:2:1: nodez: unknown key 'nodez' (allowed: clock, description, machines, name, network, nodes, record, stall_warning_s, stop_grace_s)
