# The first command's budget (`harness run --suite smoke`): H3DP and DP trained and evaluated on one
# easy task in minutes on a 2-core laptop (goal: 12 minutes, both >= 30%; results/first_command/ has the
# measured run). It shows the comparison a user came for at a glance; it is not the paper's protocol
# (`paper`) nor the laptop study (`cpu`). Horizons and T are the paper's Meta-World values; model, data
# and epochs cut. 33 epochs since H3DP's encoders run channels-last (its train step 3x faster): at 20
# epochs H3DP read 15% and DP 30%; at 36, 45% and 40% (30% and 25% at epoch 18), but the command took
# 12.2 min alone, over the goal; at 33, 9.8 min on a faster host (H3DP 40%, DP 40%), ~11.4 estimated there.
name: quick
description: H3DP vs DP on one easy task in minutes on a laptop
defaults:
  demo_seed: 0
  demos: 20
  image_size: [64, 64]
  horizons: {obs: 2, action: 2, pred: 4}
  train:
    epochs: 33
    batch_size: 64
    lr: 3.0e-4  # as the cpu budget: ~100x fewer steps than the paper's
    betas: [0.95, 0.999]
    weight_decay: 1.0e-6
    lr_schedule: cosine
    warmup_steps: 50
    grad_clip: null  # as Diffusion Policy's and DP3's training loops (no clipping)
    precision: fp32
    ema: true
    eval_untrained: true
    # One evaluation of the trained policy, at the end (epoch 33), beside the untrained one: an
    # evaluation of a policy that cannot act yet runs every episode to the 200-step cap (~50 s here).
    # With a second one (at epoch 18 of 36) the command took 13.0 min alone, 12.2 without (results/README.md).
    eval_every_epochs: 33
    checkpoint_every_epochs: 5
  eval:
    episodes: 20
    workers: 2
    max_episode_steps: null  # the suite's protocol cap (Meta-World: 200)
    videos: 1
    # Each worker steps its 10 episodes side by side, one batched inference for all of them, each
    # episode's noise from its own seed, and the untrained evaluation runs beside the first epochs
    # (as the cpu budget; bench/run_speed.py).
    batch: 10
    overlap: true
    # One evaluation is too few for the protocol's top-5 (it needs >= 10): its success rate.
    top_k: 1
  # Vision reliance on held-out windows (harness.evaluate.vision): does each policy use its images?
  vision_probe: {demos: 3, windows: 128, shuffles: 3, every_epochs: 11, batch_size: 64}
  diffusion:
    train_timesteps: 50
    inference_timesteps: 10
    sampler: ddim
    prediction_type: epsilon
  policies:
    dp: {encoder: light, feature_dim: 64, down_dims: [64, 128]}
    dp_depth: {encoder: light, feature_dim: 64, down_dims: [64, 128]}
    h3dp: {n_layers: 3, encoder_widths: [8, 16, 32], channels: 32, codebook_size: 128, cond_dim: 128,
           down_dims: [64, 128]}
    dp3: {point_widths: [64, 128, 256], feature_dim: 64, down_dims: [64, 128]}
    dp_dinov2: {feature_dim: 64, down_dims: [64, 128], input_size: 56}
    carp: {encoder: light, feature_dim: 64, latent_dim: 8, codebook_size: 512, tokenizer_width: 8, embed_dim: 128,
           depth: 4, heads: 4}
  policy_train:
    carp: {phases: [{name: tokenizer, epochs: 5}, {name: policy, epochs: 20}]}
  policy_diffusion:
    dp3: {prediction_type: sample, inference_timesteps: 10}
suites: {}
resources:
  train: {cpus: 2}
  collect: {cpus: 1}
