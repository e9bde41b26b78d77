# The cpu budget with the H3DP paper's p-masking (Appendix D.3: proprioception zeroed per sample with
# p = 1 - t/T over training) for every image method that has it, DP, DP (w/ depth) and H3DP alike: at
# the cpu budget without it they act from proprioception and ignore their images (issue 31, item 4;
# results/README.md, "Vision reliance"). DP3 (point clouds, which it uses at cpu already), DP-DINOv2
# and CARP train as in cpu. Not the paper budget's default: the paper p-masks its real-world tasks only.
name: cpu_pmask
description: the cpu budget with proprioception p-masked (Appendix D.3) for DP, DP (w/ depth) and H3DP
extends: cpu
defaults:
  policies:
    dp: {proprio_mask: true}
    dp_depth: {proprio_mask: true}
    h3dp: {proprio_mask: true}
    # The blind control has proprioception alone: masking it would leave it nothing to act from.
    dp-blind: {proprio_mask: false}
