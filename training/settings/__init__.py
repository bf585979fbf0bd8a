"""A trial's settings and identity: ``TrainConfig`` and its presets, each field's role."""
