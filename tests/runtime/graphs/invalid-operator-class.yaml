name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Countr
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:4:15: nodes[0].operator: cannot import operator 'atlas_flow.examples:Countr': AttributeError: module 'atlas_flow.examples' has no attribute 'Countr' (expected 'package.module:Class' importable from this environment)
