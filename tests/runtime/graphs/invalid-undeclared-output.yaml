name: x
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
  - id: double
    operator: atlas_flow.examples:Scale
    inputs: {x: counter/values}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:8:17: nodes[1].inputs.x: node 'counter' has no output 'values' (outputs: value)
