name: broken
nodes:
  - id: a
    operator: [atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:11: (yaml): expected ',' or ']', but got ':' (check indentation and quoting)
