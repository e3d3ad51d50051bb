name: x
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
    outputs: [value, total]
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:6:22: nodes[0].outputs[1]: Counter does not declare output 'total' (outputs: value)
