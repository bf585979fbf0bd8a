"""Training: joins ``diagrams`` (Drake) and ``models`` (PyTorch).

The modules at this level are the commands (``python -m training.train``, ``.evaluate``,
``.experiment``, ``.report``...), each thin; the subpackages are the layers they use:
``settings`` (a trial's settings and identity; imports neither torch nor pydrake), ``runs`` (the
run folder, its files and checkpoints), ``learning`` (the algorithm, callbacks, envs and the
loop) and ``results`` (the paper's own data, Table 1, the findings and the curves).
"""
