name: x
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    input: {tick: timer/hz/1}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:5: nodes[0].input: unknown key 'input' (allowed: command, description, ends_graph, env, id, inputs, machine, operator, outputs, params, required, restart)
