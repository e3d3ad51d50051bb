name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/2}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:6:9: nodes[1].id: duplicate node id 'a' (first defined at nodes[0])
