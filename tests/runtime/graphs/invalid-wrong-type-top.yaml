name: x
stop_grace_s: soon
network: {listen: tcp/127.0.0.1:7447}
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:2:15: stop_grace_s: expected float, got str
# expect: FILE:3:19: network.listen: expected list, got str
