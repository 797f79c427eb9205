"""Model bundles and autoregressive ONNX inference (no FastAPI, no torch)."""

from app.inference.features import SpeechFeatures
from app.inference.generator import GestureModel

__all__ = ["GestureModel", "SpeechFeatures"]
