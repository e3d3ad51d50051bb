name: x
nodes:
  - id: b
    operator: atlas_flow.examples:Scale
    inputs: {x: 42}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:17: nodes[0].inputs.x: expected str | mapping, got int (a string; or a mapping with keys: source, queue, latched, feedback)
