# The cpu budget's models and data trained 10x as long (issue 31, item 4: the budget where the image
# policies start to use their images): 500 epochs (15,500 steps on button-press-topdown), an
# evaluation every 50 epochs (10 trained ones: a top-5 of 10, the protocol's 2k) and vision reliance
# every 10. Hours per run here: resumable, run it in pieces.
name: long
description: the cpu budget's models trained 10x as long, vision reliance every 10 epochs
extends: cpu
defaults:
  train:
    epochs: 500
    eval_every_epochs: 50
    checkpoint_every_epochs: 5
  vision_probe: {every_epochs: 10}
  # CARP's two phases, each 10x the cpu budget's.
  policy_train:
    carp: {phases: [{name: tokenizer, epochs: 100}, {name: policy, epochs: 500}]}
suites:
  maniskill:
    train: {epochs: 400, eval_every_epochs: 40, checkpoint_every_epochs: 4}
  robosuite:
    train: {epochs: 1500, eval_every_epochs: 150, checkpoint_every_epochs: 15}
  adroit:
    train: {epochs: 200, eval_every_epochs: 20, checkpoint_every_epochs: 2}
