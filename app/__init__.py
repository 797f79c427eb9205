"""Speech-Gesture GAN inference service and runtime library."""

__version__ = "0.1.0"
