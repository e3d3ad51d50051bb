name: x
nodes:
  - id: a
    operator: atlas_flow.examples.Counter
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:4:15: nodes[0].operator: operator 'atlas_flow.examples.Counter' is not of the form package.module:Class (e.g. atlas_flow.examples:Counter)
