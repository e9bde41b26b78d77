"""H3DP: Triply-Hierarchical Diffusion Policy (depth-aware layering, multi-scale visual
representation, hierarchical action generation). Read top to bottom: configuration_h3dp.py,
layering.py, multiscale.py, modeling_h3dp.py."""
