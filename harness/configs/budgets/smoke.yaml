# Seconds to a few minutes per run, for tests and `harness run --suite smoke`: proves the path, not a result.
name: smoke
description: end-to-end check in minutes; success rates mean nothing
defaults:
  demo_seed: 0
  demos: 3
  image_size: [48, 48]
  horizons: {obs: 2, action: 2, pred: 4}
  train:
    epochs: 10  # 10 evaluations: every budget evaluates at least 2k times (k = 5 on Meta-World)
    batch_size: 32
    lr: 3.0e-4
    betas: [0.95, 0.999]
    weight_decay: 1.0e-6
    lr_schedule: cosine
    warmup_steps: 5
    grad_clip: null  # as Diffusion Policy's and DP3's training loops (no clipping)
    precision: fp32
    ema: true
    eval_untrained: true
    eval_every_epochs: 1
    checkpoint_every_epochs: 1
  eval:
    episodes: 2
    workers: 1
    max_episode_steps: 30
    videos: 1
  # Vision reliance (harness.evaluate.vision) on a few held-out windows: the path, not a measurement.
  vision_probe: {demos: 1, windows: 16, shuffles: 2, every_epochs: 5, batch_size: 16}
  diffusion:
    train_timesteps: 20
    inference_timesteps: 4
    sampler: ddim
    prediction_type: epsilon
  policies:
    dp: {encoder: light, feature_dim: 32, down_dims: [32, 64]}
    dp_depth: {encoder: light, feature_dim: 32, down_dims: [32, 64]}
    h3dp: {encoder_widths: [8, 16], channels: 16, codebook_size: 32, cond_dim: 32, down_dims: [32, 64]}
    dp3: {point_widths: [32, 64], feature_dim: 32, down_dims: [32, 64]}
    # DINOv2 ViT-S/14 at 42 px (3 x 3 patches); weights `auto`: pretrained when present, else a clear error.
    dp_dinov2: {feature_dim: 32, down_dims: [32, 64], input_size: 42}
    carp: {feature_dim: 32, latent_dim: 16, codebook_size: 32, tokenizer_width: 32, embed_dim: 32, depth: 1, heads: 2}
  # CARP trains its tokenizer, then its transformer (one trainer, two phases).
  policy_train:
    carp: {phases: [{name: tokenizer, epochs: 2}, {name: policy, epochs: 10}]}
  policy_diffusion:
    dp3: {prediction_type: sample}
suites: {}
# What one job asks a grid backend for (`harness run --backend ray`): a smoke run fits one core.
resources:
  train: {cpus: 1}
  collect: {cpus: 1}
