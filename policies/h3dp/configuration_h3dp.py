from __future__ import annotations

from dataclasses import dataclass

from policies.common.proprio import check_dropout


@dataclass(frozen=True)
class H3DPConfig:
    # --- depth-aware layering (Section 3.1, Eq. 1) ---
    layering: str = "lid"  # lid (Eq. 1) | gmm (Appendix E.3) | none (one layer: the whole RGB-D image)
    n_layers: int = 3  # N; the paper uses 4 on Adroit and Meta-World Hard/Hard++, 3 elsewhere
    keep_far_layer: bool = False  # Algorithm 1 encodes layers 0..N-1 and drops layer N
    depth_range: str = "fixed"  # fixed (the suite's workspace range) | per_frame (each frame's min/max)
    eps: float = 1e-6
    # --- multi-scale visual representation (Section 3.2, Algorithm 1) ---
    multiscale: bool = True  # off: one scale, the finest (h_K, w_K)
    scales: tuple[tuple[int, int], ...] = ((1, 1), (3, 3), (5, 5), (7, 7))  # Meta-World, Appendix A
    channels: int = 32  # C, per layer
    encoder_widths: tuple[int, ...] = (16, 32, 32)  # VQGAN-style encoder widths per layer
    codebook_size: int = 128  # V, per layer
    # off: Q (Eq. 2) is the identity, f̂_k the continuous residual pyramid (an ablation, not in the paper;
    # docs/design-choices.md, "Levers against the shortcut")
    vector_quantize: bool = True
    beta: float = 0.25  # Eq. 3
    # Weight of L_consistency (Appendix B; the paper gives no value). At 1.0 the commitment terms, summed
    # over every scale down to the 1x1 map, pull the encoder's features onto their coarse reconstructions
    # faster than the diffusion loss can shape them: on a task whose actions only the image tells, H3DP
    # read nothing after 1,000 steps (reliance 0.000; 0.1: +2.7 by 500 steps, as DP). docs/design-choices.md,
    # "Residual quantisation".
    alpha: float = 0.1
    cond_dim: int = 128  # per observation step, after the projection of f̂_k
    crop_fraction: float = 0.9
    # --- hierarchical action generation (Section 3.3) ---
    hierarchical_action: bool = True  # off: every denoising step conditions on f̂_K
    stage_boundaries: tuple[float, ...] = (0.0, 0.4, 0.6, 0.8, 1.0)  # {tau_k / T}
    train_condition: str = "final"  # final (Eq. 5: f̂_K) | stage (f̂_k of the sampled t's stage)
    # --- proprioception ---
    use_proprio: bool = True
    proprio_mask: bool = False  # Appendix D.3: mask with probability p = 1 - progress over training
    # Levers against the proprioceptive shortcut, as DP's (off in every budget; not in the paper): a
    # LayerNorm on each scale's projected visual condition, and proprioception dropped per sample.
    visual_norm: bool = False
    proprio_dropout: float = 0.0
    # --- denoiser ---
    down_dims: tuple[int, ...] = (64, 128)
    step_embed_dim: int = 64
    kernel_size: int = 3

    def __post_init__(self):
        if self.layering not in ("lid", "gmm", "none"):
            raise ValueError(f"layering must be lid, gmm or none, got {self.layering!r}")
        if self.depth_range not in ("fixed", "per_frame"):
            raise ValueError(f"depth_range must be fixed or per_frame, got {self.depth_range!r}")
        if not 1 <= self.n_layers <= 8:
            raise ValueError(f"n_layers must be in 1..8, got {self.n_layers}")
        check_dropout(self.proprio_dropout)
        if self.train_condition not in ("final", "stage"):
            raise ValueError(f"train_condition must be final or stage, got {self.train_condition!r}")
        if len(self.stage_boundaries) != len(self.scales) + 1 or list(self.stage_boundaries) != sorted(
                self.stage_boundaries) or self.stage_boundaries[0] != 0.0 or self.stage_boundaries[-1] != 1.0:
            raise ValueError("stage_boundaries must rise from 0 to 1 with one stage per scale")

    @property
    def encoded_layers(self) -> int:
        """How many layer images are encoded."""
        if self.layering == "none":
            return 1
        return self.n_layers + 1 if self.keep_far_layer else self.n_layers

    @property
    def active_scales(self) -> tuple[tuple[int, int], ...]:
        return tuple(self.scales) if self.multiscale else (tuple(self.scales[-1]),)
