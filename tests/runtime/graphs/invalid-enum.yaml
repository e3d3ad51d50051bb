name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
  - id: b
    operator: atlas_flow.examples:Scale
    inputs:
      x: {source: a/value, queue: {policy: newest}}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:9:44: nodes[1].inputs.x.queue.policy: invalid enum value 'newest' (one of: latest, fifo, block)
