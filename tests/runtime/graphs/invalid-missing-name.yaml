nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:1:1: (top level): missing required key 'name' (add 'name:')
