"""Model bundles and autoregressive ONNX inference (no FastAPI, no torch)."""
