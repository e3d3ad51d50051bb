name: x
nodes:
  - id: double
    operator: atlas_flow.examples:Scale
    inputs: {x: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:17: nodes[0].inputs.x: a timer delivers atlas_flow.messages:Tick but input 'x' expects atlas_flow.examples:Scalar (connect a node output of that type)
