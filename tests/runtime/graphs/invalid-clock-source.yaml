name: x
clock: sim
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:2:8: clock: a sim clock needs one source publishing atlas_flow.messages:Clock (clock: {mode: sim, source: node/output})
