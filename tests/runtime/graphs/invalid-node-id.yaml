name: x
nodes:
  - id: 2fast
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:3:9: nodes[0].id: invalid node id '2fast' (letters, digits, '_' and '-', starting with a letter; not 'timer' or 'external')
