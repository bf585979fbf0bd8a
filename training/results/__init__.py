"""Results: our runs against the paper's Table 1, claims and curves (``training.report``)."""
