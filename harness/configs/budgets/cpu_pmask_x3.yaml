# The cpu_pmask budget trained 3x as long, with vision reliance every 5 epochs. At cpu_pmask's length
# DP reads its images on button-press-topdown (+1.61) and pick-place-wall (+0.55), but hardly on hammer
# (+0.12, still rising at the end) and not on peg-insert-side or soccer (issue 31, item 5;
# results/README.md, "Vision reliance"). p-masking's p = 1 - t/T stretches with the run, so the
# image methods spend 3x as many steps with their proprioception mostly masked.
name: cpu_pmask_x3
description: cpu_pmask trained 3x as long (150 epochs), vision reliance every 5 epochs, 10 evaluations
extends: cpu_pmask
defaults:
  train:
    epochs: 150
    eval_every_epochs: 15
    checkpoint_every_epochs: 5
  vision_probe: {every_epochs: 5}
  # CARP trains in two phases (cpu: 10 + 50 epochs); both 3x.
  policy_train:
    carp: {phases: [{name: tokenizer, epochs: 30}, {name: policy, epochs: 150}]}
suites:
  maniskill:
    train: {epochs: 120, eval_every_epochs: 12, checkpoint_every_epochs: 4}
  robosuite:
    train: {epochs: 450, eval_every_epochs: 45, checkpoint_every_epochs: 15}
  adroit:
    train: {epochs: 60, eval_every_epochs: 6, checkpoint_every_epochs: 2}
