# A graph on a simulated clock published by one of its nodes.
name: simclock
clock: {mode: sim, source: clock/clock}
nodes:
  - id: clock
    operator: runtime_test_ops:ClockSource
    inputs: {tick: timer/hz/100}
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/10}
