"""CanonNav training (torch): dataset format, pseudo-labels, the seven losses and the training loop."""
