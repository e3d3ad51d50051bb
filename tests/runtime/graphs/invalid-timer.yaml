name: x
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/0}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:20: nodes[0].inputs.tick: bad timer source 'timer/hz/0' (timer/hz/N or timer/ms/N with N > 0)
