name: x
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
  - id: pong
    operator: atlas_flow.examples:Pong
    inputs: {ping: counter/value}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:8:20: nodes[1].inputs.ping: type mismatch: counter/value publishes atlas_flow.examples:Scalar but input 'ping' expects atlas_flow.examples:Blob (outputs of that type: pong/pong)
