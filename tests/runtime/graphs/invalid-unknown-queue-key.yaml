name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
  - id: b
    operator: atlas_flow.examples:Scale
    inputs:
      x: {source: a/value, queue: {policy: fifo, length: 4}}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:9:50: nodes[1].inputs.x.queue.length: unknown key 'length' (allowed: policy, size)
