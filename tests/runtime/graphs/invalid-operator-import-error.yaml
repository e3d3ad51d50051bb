name: x
nodes:
  - id: a
    operator: runtime_test_broken:Op
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:4:15: nodes[0].operator: cannot import operator 'runtime_test_broken:Op': RuntimeError: this module is broken on purpose (expected 'package.module:Class' importable from this environment)
