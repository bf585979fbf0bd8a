"""The paper's own numbers and claims, as data: what ``training.report`` tests our runs against.

Sources: the paper's Table 1 and its Section IV (Experiments); what the authors' code ran is in
docs/reference/authors_code.md.
"""

from __future__ import annotations

# Table 1: (task, model) -> mean over 5 runs, and its "+-": the within-run standard deviation
# over the last 100k steps, averaged over runs (the caption).
TABLE1 = {
    ("planar", "cnn-gn"): (250, 22.7), ("planar", "cnn-mlp"): (251, 21.1),
    ("planar", "cnn-mlp-img"): (175, 42.1), ("planar", "gn"): (262, 13.4),
    ("planar", "mlp"): (272, 9.3), ("iiwa", "cnn-gn"): (-94, 22.9),
    ("iiwa", "cnn-mlp"): (-102, 26.3), ("iiwa", "cnn-mlp-img"): (-408, 52.2),
    ("iiwa", "gn"): (-61, 15.9), ("iiwa", "mlp"): (-63, 14.3),
}  # fmt: skip
BUDGET = 1_000_000  # env steps a trial of the paper's trains

# The task whose runs stand for a paper task's image cells, where not the task of its name: the
# iiwa's run on the authors' scene, as stage 2's scene rule decided (docs/table1.md).
IMAGE_SCENES = {"iiwa": "iiwa-authors-scene"}


def cell_task(task: str, label: str, scenes: dict[str, str]) -> str:
    """Our task whose runs of ``label`` stand for the paper's cell of ``task``: the image
    models' (and their ablations') from ``scenes``, the state models' ``task`` itself."""
    return scenes.get(task, task) if label.startswith("cnn-") else task


# Section IV's comparisons of two cells' final returns: (claim, task, a, b, kind), kind
# "same" (no significant difference) or "less" (a below b).
COMPARISONS = (
    ("2D: CNN-GN matches GN", "planar", "cnn-gn", "gn", "same"),
    ("2D: no significant CNN-GN vs CNN-MLP difference", "planar", "cnn-gn", "cnn-mlp", "same"),
    ("2D: CNN-MLP-IMG worse than CNN-GN", "planar", "cnn-mlp-img", "cnn-gn", "less"),
    ("3D: CNN-MLP-IMG fails (worse than CNN-GN)", "iiwa", "cnn-mlp-img", "cnn-gn", "less"),
    ("3D: CNN-GN and CNN-MLP at parity after 1M", "iiwa", "cnn-gn", "cnn-mlp", "same"),
    ("input models help (2D CNN-GN)", "planar", "cnn-gn (no input models)", "cnn-gn", "less"),
    ("shared node-level heads worse (3D GN)", "iiwa", "gn (shared node actions)", "gn", "less"),
)
# "CNN-GN learns faster than CNN-MLP until about 325k steps" (3D): mean return up to there.
EARLY_UNTIL = 325_000
# "GN and MLP near -60 after 400-500k steps" (3D): within 15 of it (about GN's +-, 15.9).
NEAR_OPTIMAL = (-60, 15, (400_000, 500_000))
# "CNN-GN reaches the target in about 85 % of episodes" (3D): within 75-95 %.
SUCCESS_BAND = (0.75, 0.95)
