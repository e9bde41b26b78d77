"""DP3 (Ze et al. 2024): 3D Diffusion Policy on sparse point clouds from depth."""
