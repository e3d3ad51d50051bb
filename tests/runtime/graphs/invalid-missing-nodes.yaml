name: nothing
# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:1:1: (top level): missing required key 'nodes' (a list of nodes)
