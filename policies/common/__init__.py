"""Parts every diffusion policy shares: U-Net, noise schedulers, normaliser, image encoders."""
