"""Ready-made experiments: the paper's numerical example (Section V)."""
