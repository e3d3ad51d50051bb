"""The ``learned`` encoder: a compact dense network trained on rendered sim frames to put each
pixel into MiniLM's text space (through the project's 24-d PCA basis).

- ``net``: the network, its input preparation, and the weights file (npz) with its checks;
- ``prompts``: the words it is trained on, and the prompts held out for evaluation;
- ``dataset``: renders cached training/evaluation frames from seeded worlds;
- ``train``: the LSeg-style loss and the training loop.
"""
