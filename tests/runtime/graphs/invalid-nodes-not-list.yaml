name: x
nodes: {id: a}
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:2:8: nodes: expected a list of nodes
