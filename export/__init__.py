"""CanonNav torch side: the network, DINOv3 + LoRA backbone, and the ONNX export."""
