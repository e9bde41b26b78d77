# The paper budget with cpu_pmask's one change: p-masking of proprioception (Appendix D.3, p = 1 - t/T)
# for every image method of the study alike, DP, DP (w/ depth) and H3DP; DP3, DP-DINOv2 and CARP train
# as in paper, as at cpu_pmask. Item 5 of issue 31 at the paper's length,
# for a GPU cluster: at cpu_pmask_x3 (150 epochs) the image methods read their images but have not fit
# their own demos (results/README.md, "Do they fit their demos?"). Not the paper budget's default: the
# paper p-masks its real-world tasks only.
name: paper_pmask
description: the paper budget with proprioception p-masked (Appendix D.3) for DP, DP (w/ depth) and H3DP
extends: paper
defaults:
  policies:
    dp: {proprio_mask: true}
    dp_depth: {proprio_mask: true}
    h3dp: {proprio_mask: true}
    # The blind control has proprioception alone: masking it would leave it nothing to act from.
    dp-blind: {proprio_mask: false}
