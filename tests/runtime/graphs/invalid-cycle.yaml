name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Scale
    inputs: {x: c/y}
  - id: b
    operator: atlas_flow.examples:Scale
    inputs: {x: a/y}
  - id: c
    operator: atlas_flow.examples:Scale
    inputs: {x: b/y}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:8:13: nodes[1].inputs: cycle without a latched or feedback edge: a -> b -> c -> a (mark one input on the loop 'latched: true' or 'feedback: true')
