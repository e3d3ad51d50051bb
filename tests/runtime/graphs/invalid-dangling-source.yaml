name: x
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
  - id: double
    operator: atlas_flow.examples:Scale
    inputs: {x: countr/value}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:8:17: nodes[1].inputs.x: source 'countr/value' names no node 'countr' (nodes: counter, double)
