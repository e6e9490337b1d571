"""A trained net in the forms a flight computer runs: ONNX, fp32 and int8 (`aerofdc export`)."""
