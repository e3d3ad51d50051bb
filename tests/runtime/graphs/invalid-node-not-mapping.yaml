name: x
nodes:
  - atlas_flow.examples:Counter
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:3:5: nodes[0]: expected a mapping, got a string (keys: id, operator, command, machine, description, params, inputs, outputs, restart, required, ends_graph, env)
