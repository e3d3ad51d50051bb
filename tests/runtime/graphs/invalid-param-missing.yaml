name: x
nodes:
  - id: sink
    operator: runtime_test_ops:SlowSink
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:3:5: nodes[0].params: missing required key 'path' (add 'path:')
