name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Scalar
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:4:15: nodes[0].operator: atlas_flow.examples:Scalar is not an Operator subclass (an operator class derives from atlas_flow.operator:Operator)
