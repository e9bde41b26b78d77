# What learns on a 2-core laptop in tens of minutes. Horizons and diffusion steps are the paper's
# Meta-World values (T_o=2, T_a=2, T_p=4; T=50, DDIM); model, image size, data and epochs are cut.
name: cpu
description: learns on a 2-core laptop in tens of minutes per run
defaults:
  demo_seed: 0
  demos: 30
  image_size: [84, 84]
  horizons: {obs: 2, action: 2, pred: 4}
  train:
    epochs: 50
    batch_size: 64
    lr: 3.0e-4  # higher than the paper's 1e-4: ~100x fewer steps
    betas: [0.95, 0.999]
    weight_decay: 1.0e-6
    lr_schedule: cosine
    warmup_steps: 100
    grad_clip: null  # as Diffusion Policy's and DP3's training loops (no clipping)
    # bf16 autocast is slower on this 2-core CPU for every policy at this size (train step vs fp32:
    # DP 1.89x, DP-depth 2.61x, H3DP 1.02x, DP3 2.35x, CARP 1.18x; bench/policy_latency.py --precisions).
    precision: fp32
    ema: true
    eval_untrained: true
    eval_every_epochs: 5  # 10 evaluations = 2k: the top-5 is a top-5, not the mean of the curve
    checkpoint_every_epochs: 5
  eval:
    episodes: 20
    workers: 2
    max_episode_steps: null  # the suite's protocol cap (Meta-World: 200)
    videos: 1
    # Each worker steps its 10 episodes side by side, one batched inference for all of them, each
    # episode's noise from its own seed; training goes on while the workers evaluate a snapshot. Together,
    # 10-epoch runs 1.19x (H3DP) and 1.65x (DP) faster, every episode the same outcome and length
    # (bench/run_speed.py, results/bench/run_speed.md; docs/design-choices.md, "Run speed").
    batch: 10
    overlap: true
  # Vision reliance (harness.evaluate.vision): the loss on 256 held-out windows of 5 demos from demo
  # seed 9999 with true and with shuffled visual input, at epoch 0, with every evaluation and at the end.
  vision_probe: {demos: 5, windows: 256, shuffles: 3, every_epochs: 5, batch_size: 64}
  diffusion:
    train_timesteps: 50
    inference_timesteps: 10
    sampler: ddim
    prediction_type: epsilon
  policies:
    dp: {encoder: light, feature_dim: 64, down_dims: [64, 128]}
    dp_depth: {encoder: light, feature_dim: 64, down_dims: [64, 128]}
    # Paper structure (N=3, K=4 scales, boundaries {0,.4,.6,.8,1}); small widths for the CPU.
    h3dp: {n_layers: 3, encoder_widths: [8, 16, 32], channels: 32, codebook_size: 128, cond_dim: 128,
           down_dims: [64, 128]}
    dp3: {point_widths: [64, 128, 256], feature_dim: 64, down_dims: [64, 128]}
    # DINOv2 ViT-S/14 at 84 px (6 x 6 patches); pretrained weights from a local file (see docs/design-choices.md).
    dp_dinov2: {feature_dim: 64, down_dims: [64, 128], input_size: 84}
    # CARP: scales 1..4 over the T_p=4 chunk; its per-dimension tokenizers at CARP's own (small) size
    # (z_channels 8, vocab 512); a 4-block transformer about the U-Net's size.
    carp: {encoder: light, feature_dim: 64, latent_dim: 8, codebook_size: 512, tokenizer_width: 8, embed_dim: 128,
           depth: 4, heads: 4}
  # CARP trains its tokenizer, then its transformer (one trainer, two phases; evaluations in the second).
  policy_train:
    carp: {phases: [{name: tokenizer, epochs: 10}, {name: policy, epochs: 50}]}
  # DP3's own diffusion settings (Ze et al. 2024): sample prediction, DDIM with 10 steps.
  policy_diffusion:
    dp3: {prediction_type: sample, inference_timesteps: 10}
suites:
  # ManiSkill: the paper's horizons (Appendix A), T_o 2, T_a 8, T_p 16. 30 motion-planned PickCube
  # demos (2,076 frames) make 30 batches of 64 an epoch, so 40 epochs are 1,200 steps, with an
  # evaluation every 4; the suite's episode caps. That is fewer steps than the Meta-World runs'
  # 1,550-2,100 (60 epochs would match them): H3DP's step costs ~1.3 s here at T_p 16 and 84x84, and
  # 40 epochs keep H3DP, DP and DP3 on PickCube within one sitting (an hour and a half).
  maniskill:
    horizons: {obs: 2, action: 8, pred: 16}
    train: {epochs: 40, eval_every_epochs: 4, checkpoint_every_epochs: 4}
  # robosuite (not in the paper): Diffusion Policy's robomimic horizons, T_o 2, T_a 8, T_p 16.
  # The scripted demos are short (Lift ~40 steps: 30 demos make 15 batches an epoch), so 150 epochs
  # (2,250 steps, about the Meta-World runs' count) with an evaluation every 15. Episodes stop at 120
  # steps instead of the suite's 400 (3x a Lift demo): a failing episode renders at ~18 frames/s
  # here, and 400 would spend most of a run on failures.
  robosuite:
    horizons: {obs: 2, action: 8, pred: 16}
    train: {epochs: 150, eval_every_epochs: 15, checkpoint_every_epochs: 15}
    eval: {max_episode_steps: 120}
  # Adroit: the paper's N = 4 layers and its Adroit scales (Appendix A), at the cpu widths. 30 RL-expert
  # demos of 200 steps (every episode runs to its cap: success is scored at the last step) make 94
  # batches an epoch, so 20 epochs are 1,880 steps, about the Meta-World runs' count, with an
  # evaluation every 2.
  adroit:
    policies: {h3dp: {n_layers: 4, scales: [[1, 1], [3, 3], [5, 5], [6, 6]]}}
    train: {epochs: 20, eval_every_epochs: 2, checkpoint_every_epochs: 2}
# A training job trains and runs its 2 evaluation workers: both cores of a laptop.
resources:
  train: {cpus: 2}
  collect: {cpus: 1}
