name: x
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1, reset: timer/hz/2}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:32: nodes[0].inputs.reset: Counter has no input 'reset' (inputs: tick)
