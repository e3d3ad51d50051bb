# several problems at once, reported in file order
name: many
machines:
  robot: {}
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    machine: robt
    params: {step: fast}
    inputs: {tick: timer/hz/1}
  - id: double
    operator: atlas_flow.examples:Scale
    inputs: {x: counter/valu}
    restart: {policy: sometimes}
  - id: sink
    operator: atlas_flow.examples:Collect
    inputs: {x: doubel/y}
    colour: blue
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:8:14: nodes[0].machine: machine 'robt' is not declared (declared: robot)
# expect: FILE:9:20: nodes[0].params.step: expected float, got str
# expect: FILE:13:17: nodes[1].inputs.x: node 'counter' has no output 'valu' (outputs: value)
# expect: FILE:14:23: nodes[1].restart.policy: invalid enum value 'sometimes' (one of: never, on-failure, always)
# expect: FILE:17:17: nodes[2].inputs.x: source 'doubel/y' names no node 'doubel' (nodes: counter, double, sink)
# expect: FILE:18:5: nodes[2].colour: unknown key 'colour' (allowed: command, description, ends_graph, env, id, inputs, machine, operator, outputs, params, required, restart)
