- id: a
  operator: atlas_flow.examples:Counter
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:1:1: (top level): expected a mapping, got a list (a graph is a mapping with keys name, nodes, ...; see `atlas-flow schema`)
