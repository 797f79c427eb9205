"""Torch side: demo corpus, dataset building, GAN model and training, evaluation, ONNX export."""
