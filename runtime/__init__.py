"""CanonNav lean runtime: canonicalization, ONNX inference, DDPM sampling and path selection (no torch)."""
