name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
    restart: {policy: on-failure, max: three}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:6:40: nodes[0].restart.max: expected int, got str
