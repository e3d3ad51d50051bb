name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    command: [sleep, "1"]
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:3:5: nodes[0]: a node needs exactly one of 'operator' or 'command' (operator: package.module:Class)
