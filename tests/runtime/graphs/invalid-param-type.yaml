name: x
nodes:
  - id: double
    operator: atlas_flow.examples:Scale
    params: {factor: lots}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:22: nodes[0].params.factor: expected float, got str
