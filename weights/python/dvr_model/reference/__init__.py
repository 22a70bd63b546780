"""PyTorch reference models (the semantic oracle the runtime is checked against)."""
