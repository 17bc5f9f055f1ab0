"""Local-controller updates: the KL-constrained LQR step (LQR-FLM), initial controllers."""
