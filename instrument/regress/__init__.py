"""The Ω regressor (paper Sec. 4.2): training sets, training (optional torch), ONNX inference."""
