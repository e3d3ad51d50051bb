name: x
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/1}
  - id: double
    operator: atlas_flow.examples:Scale
    inputs:
      x: {source: counter/value, queue: {policy: fifo, size: 0}}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:9:62: nodes[1].inputs.x.queue.size: queue size must be >= 1, got 0
