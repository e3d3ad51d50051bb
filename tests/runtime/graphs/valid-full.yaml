# Every section and input form of the file format in one valid graph.
name: full
description: all the features the checker knows
network:
  mode: peer
  listen: [tcp/127.0.0.1:7601]
  zenoh: {"transport/unicast/lowlatency": false}
stop_grace_s: 1.5
record: {path: "runs/{name}-{stamp}.mcap", topics: ["counter/*", "sum/sum"], compression: lz4}
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    params: {start: 1, step: 0.5, limit: 100}
    inputs: {tick: timer/hz/20}
    restart: {policy: always, max: 2, backoff_s: 0.1}
    required: true
  - id: offset
    operator: atlas_flow.examples:Counter
    inputs:
      tick: {source: timer/ms/250}
  - id: double
    operator: atlas_flow.examples:Scale
    params: {factor: 2}
    inputs:
      x: {source: counter/value, queue: {policy: fifo, size: 8}}
    outputs: [y]
  - id: sum
    operator: atlas_flow.examples:Sum
    inputs:
      a: double/y
      b: {source: feedback/y, feedback: true}
  - id: feedback
    operator: atlas_flow.examples:Scale
    params: {factor: 0.5}
    inputs:
      x: {source: sum/sum, queue: {policy: block, size: 2}}
  - id: task
    operator: atlas_flow.examples:Scale
    inputs:
      x: {source: external/prompt, latched: true}
  - id: sink
    operator: atlas_flow.examples:Collect
    params: {count: 10}
    inputs: {x: sum/sum}
    ends_graph: true
  - id: tool
    command: [sleep, "30"]
    outputs: [anything]
    env: {FOO: bar}
    restart: {policy: never}
  - id: tail
    operator: atlas_flow.examples:Collect
    inputs: {x: tool/anything}
