# The smallest useful graph: one operator on a timer.
name: minimal
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/10}
