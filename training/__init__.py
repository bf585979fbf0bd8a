"""Training: joins ``diagrams`` (Drake) and ``models`` (PyTorch).

The modules at this level are the commands (``python -m training.train``, ``.evaluate``,
``.experiment``, ``.report``...), each thin; the subpackages are the layers they use:
``settings`` (a trial's settings and identity; imports neither torch nor pydrake), ``runs`` (the
run folder's layout), ``learning`` (the algorithm, callbacks, checkpoints, envs and the loop)
and ``results`` (the paper's own data, Table 1, the findings and the curves). ``files`` (atomic
writes, bounded reads) serves them all.
"""
