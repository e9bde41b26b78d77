# The paper's settings (H3DP, Appendix A "Hyperparameters"). Values per benchmark are transcribed
# from its tables; the source table is named on each block. Values the paper does not give are
# marked "not in the paper" with where they come from.
name: paper
description: paper-scale settings (Appendix A); a GPU/cluster job
defaults:
  demo_seed: 0
  # Appendix C: 50 demos for MetaWorld, Adroit and RoboTwin.
  demos: 50
  image_size: [128, 128]
  horizons: {obs: 2, action: 2, pred: 4}
  train:
    epochs: 3000  # Section 4.1.1 ("evaluate 20 episodes every 200 training epochs"); DP3's 3000 epochs
    batch_size: 128  # not in the paper: DP3's MetaWorld batch size
    lr: 1.0e-4
    betas: [0.95, 0.999]
    weight_decay: 1.0e-6
    lr_schedule: cosine
    warmup_steps: 500  # not in the paper: Diffusion Policy's default
    grad_clip: null  # not in the paper; Diffusion Policy's and DP3's training loops do not clip
    # not in the paper; fp32 as the baselines' code, until bench/gpu_check.py has measured bf16 on a GPU
    precision: fp32
    ema: true  # not in the paper: Diffusion Policy's EMA (power 0.75, max decay 0.9999)
    eval_every_epochs: 200  # Section 4.1.1
    checkpoint_every_epochs: 50
  eval:
    episodes: 20  # Section 4.1.1
    workers: 8
    max_episode_steps: null  # the suite's own cap
    videos: 2
  # Not in the paper: vision reliance (harness.evaluate.vision) with every evaluation, on 512
  # held-out windows of 10 demos from demo seed 9999.
  vision_probe: {demos: 10, windows: 512, shuffles: 3, every_epochs: 200, batch_size: 128}
  diffusion:
    train_timesteps: 50
    inference_timesteps: 20
    sampler: ddim
    prediction_type: epsilon
  policies:
    # U-Nets, not in the paper: Diffusion Policy's code (train_diffusion_unet_hybrid_workspace.yaml) and
    # DP3's (dp3.yaml) both use down_dims [512, 1024, 2048], kernel 5, step embedding 128; H3DP, built
    # on them, gets the same U-Net.
    dp: {encoder: resnet18, feature_dim: 64, down_dims: [512, 1024, 2048], kernel_size: 5, step_embed_dim: 128}
    dp_depth: {encoder: resnet18, feature_dim: 64, down_dims: [512, 1024, 2048], kernel_size: 5, step_embed_dim: 128}
    # H3DP: K = 4 scales and stage boundaries {0, .4, .6, .8, 1} on every benchmark (Appendix A);
    # N = 3 except Adroit and Meta-World Hard/Hard++ (N = 4, Appendix A text). Same U-Net as DP.
    h3dp: {n_layers: 3, scales: [[1, 1], [3, 3], [5, 5], [7, 7]], stage_boundaries: [0.0, 0.4, 0.6, 0.8, 1.0],
           channels: 32, encoder_widths: [16, 32, 64], codebook_size: 512, cond_dim: 256,
           down_dims: [512, 1024, 2048], kernel_size: 5, step_embed_dim: 128}
    dp3: {point_widths: [64, 128, 256], feature_dim: 64, down_dims: [512, 1024, 2048], kernel_size: 5,
          step_embed_dim: 128}
    # DINOv2 ViT-S/14 at 224 px (16 x 16 patches, DINOv2's usual size), DP's U-Net.
    dp_dinov2: {feature_dim: 64, input_size: 224, down_dims: [512, 1024, 2048], kernel_size: 5, step_embed_dim: 128}
    # CARP (Gong et al. 2024): not in the H3DP paper; DP's ResNet-18; CARP's code for the rest: one
    # tokenizer per action dimension with z_channels 8 and vocab_size 512 (svqvae, train_vae.sh), and
    # the image-task transformer of train_ar.sh (tdepth 16, tembed 160, 8 heads).
    carp: {encoder: resnet18, feature_dim: 64, latent_dim: 8, codebook_size: 512, tokenizer_width: 8,
           embed_dim: 160, depth: 16, heads: 8}
  # not in the paper: CARP's tokenizer gets a tenth of the policy's epochs.
  policy_train:
    carp: {phases: [{name: tokenizer, epochs: 300}, {name: policy, epochs: 3000}]}
  # DP3's own diffusion settings (Ze et al. 2024): sample prediction, T = 100, DDIM with 10 steps.
  policy_diffusion:
    dp3: {prediction_type: sample, train_timesteps: 100, inference_timesteps: 10, sampler: ddim}
suites:
  # Table "Hyperparameters used for MetaWorld, DexArt" (table:hyperparams0).
  metaworld:
    image_size: [128, 128]
    horizons: {obs: 2, action: 2, pred: 4}
    train: {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, lr_schedule: cosine}
    diffusion: {train_timesteps: 50, inference_timesteps: 20, sampler: ddim, prediction_type: epsilon}
    groups:
      hard: {policies: {h3dp: {n_layers: 4}}}
      hard++: {policies: {h3dp: {n_layers: 4}}}
  # Table "Hyperparameters used for Adroit" (table:hyperparams1); N = 4 (Appendix A text).
  adroit:
    image_size: [84, 84]
    horizons: {obs: 2, action: 2, pred: 4}
    train: {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, lr_schedule: cosine}
    diffusion: {train_timesteps: 50, inference_timesteps: 20, sampler: ddim, prediction_type: epsilon}
    policies: {h3dp: {n_layers: 4, scales: [[1, 1], [3, 3], [5, 5], [6, 6]]}}
  # Table "Hyperparameters used for ManiSkill" (table:hyperparams2); demos: Appendix C (1000 rigid).
  maniskill:
    demos: 1000
    image_size: [128, 128]
    horizons: {obs: 2, action: 8, pred: 16}
    train: {lr: 1.0e-4, betas: [0.9, 0.95], weight_decay: 1.0e-4, lr_schedule: one_cycle}
    diffusion: {train_timesteps: 100, inference_timesteps: 100, sampler: ddpm, prediction_type: epsilon}
    policies: {h3dp: {scales: [[1, 1], [3, 3], [5, 5], [7, 7]]}}
  # Table "Hyperparameters used for RoboTwin" (table:hyperparams3).
  robotwin:
    image_size: [180, 320]
    horizons: {obs: 3, action: 2, pred: 8}
    train: {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, lr_schedule: cosine}
    diffusion: {train_timesteps: 100, inference_timesteps: 100, sampler: ddpm, prediction_type: epsilon}
    policies: {h3dp: {scales: [[1, 3], [3, 5], [5, 7], [5, 9]]}}
  # robosuite is not in the paper: Diffusion Policy's robomimic image settings (its
  # image_*_diffusion_policy_cnn configs: 84x84, T_o 2, T_a 8, T_p 16, DDPM 100 steps, lr 1e-4,
  # AdamW (0.95, 0.999), weight decay 1e-6, cosine; 200 demos per task as robomimic's PH sets).
  robosuite:
    demos: 200
    image_size: [84, 84]
    horizons: {obs: 2, action: 8, pred: 16}
    train: {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, lr_schedule: cosine}
    diffusion: {train_timesteps: 100, inference_timesteps: 100, sampler: ddpm, prediction_type: epsilon}
# One GPU per training job (training and its 8 evaluation workers, rendering with EGL on it);
# collection is CPU work (the scripted experts act on the simulator state).
resources:
  train: {cpus: 8, gpus: 1}
  collect: {cpus: 1}
