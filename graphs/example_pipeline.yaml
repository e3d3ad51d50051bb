# A small real pipeline of the runtime's example operators: two counters, a scaler, a sum, a
# sink that ends the graph after 20 values.   atlas-flow run graphs/example_pipeline.yaml
name: example
network: {mode: peer, listen: [tcp/127.0.0.1:7461]}
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/10}
  - id: offset
    operator: atlas_flow.examples:Counter
    params: {start: 100}
    inputs: {tick: timer/hz/5}
  - id: double
    operator: atlas_flow.examples:Scale
    params: {factor: 2}
    inputs: {x: counter/value}
  - id: sum
    operator: atlas_flow.examples:Sum
    inputs: {a: double/y, b: offset/value}
  - id: sink
    operator: atlas_flow.examples:Collect
    params: {count: 20}
    inputs:
      x: {source: sum/sum, queue: {policy: fifo, size: 16}}
    ends_graph: true
