"""Diffusion Policy (Chi et al. 2023) on RGB, and on RGB-D as a 4-channel image (DP w/ depth)."""
