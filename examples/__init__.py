"""Examples of nodes that use lc_predictor's outputs (installed with the package)."""
