name: x
nodes:
  - id: a
    operator: atlas_flow.no_such_module:Counter
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:4:15: nodes[0].operator: cannot import operator 'atlas_flow.no_such_module:Counter': ModuleNotFoundError: No module named 'atlas_flow.no_such_module' (expected 'package.module:Class' importable from this environment)
