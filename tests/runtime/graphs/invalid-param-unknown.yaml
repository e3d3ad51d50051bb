name: x
nodes:
  - id: double
    operator: atlas_flow.examples:Scale
    params: {factor: 3, facter: 2}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:5:25: nodes[0].params.facter: unknown parameter 'facter' of Scale (parameters: crash_after, factor)
