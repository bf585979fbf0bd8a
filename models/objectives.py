"""What the image encoder is trained to predict: its objective, picked by name. Imports no torch.

The encoder (``models.encoder.ImageEncoder``) is a trunk (the convolutions and FC1, whose
features the policy sees) and a head that serves only its own supervised loss. An objective
says what that head predicts, from which observation its labels come, how its loss is computed,
and the loss above which the authors' restart rule abandons a run. A new objective is one entry
in ``OBJECTIVES`` (and, for a new kind of loss or output, its function in ``models.encoder``).
"""

from __future__ import annotations

from dataclasses import dataclass

LOSSES = ("mse",)
OUTPUTS = ("tanh", "linear")


@dataclass(frozen=True)
class Objective:
    labels: str  # the observation (a key of the env's) whose values the head predicts
    size: int  # the head's output size: the labels' values per frame
    output: str  # the head's last activation: "tanh" (labels in [-1, 1]) or "linear"
    loss: str  # "mse": the mean squared error over the labels' values
    # The authors' restart rule: a run whose encoder loss is above this after 50k steps is
    # abandoned (docs/table1.md); the default of ``encoder.abandon_loss``.
    abandon_loss: float

    def __post_init__(self) -> None:
        for name, valid in (("output", OUTPUTS), ("loss", LOSSES)):
            if getattr(self, name) not in valid:
                raise ValueError(
                    f"unknown {name} {getattr(self, name)!r}; valid: {', '.join(valid)}"
                )


OBJECTIVES: dict[str, Objective] = {
    # The paper's (III-D): the normalised target (x, y) in [-1, 1]^2, by MSE.
    "target": Objective(labels="target", size=2, output="tanh", loss="mse", abandon_loss=0.5),
}
DEFAULT_OBJECTIVE = "target"


def objective(name: str) -> Objective:
    """The registered objective ``name``; a ValueError lists the valid ones."""
    if name not in OBJECTIVES:
        raise ValueError(f"unknown encoder objective {name!r}; valid: {', '.join(OBJECTIVES)}")
    return OBJECTIVES[name]
