# --- expected output of 'atlas-flow check' (FILE = this file's path):
# expect: FILE:1:1: (top level): the file is empty (a graph is a mapping with keys name, nodes, ...; see `atlas-flow schema`)
