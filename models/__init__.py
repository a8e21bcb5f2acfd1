"""Bundled Ω models for the paper scene (ONNX + JSON model cards); see models/README.md."""
