"""Leaving the training code: ONNX export with metadata and sim2sim from the file alone."""
