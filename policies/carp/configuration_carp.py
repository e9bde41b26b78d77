"""CARP: Coarse-to-fine AutoRegressive Policy (Gong et al. 2024), the paper's Appendix E baseline."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CARPConfig:
    # --- observation encoder (DP's) ---
    encoder: str = "light"  # light | resnet18
    feature_dim: int = 64
    encoder_channels: tuple[int, ...] = (16, 32, 64, 64)
    crop_fraction: float = 0.9
    use_proprio: bool = True
    # --- multi-scale action tokenizer (stage 1) ---
    # per_dimension (CARP's code): one VQ-VAE per action dimension (own encoder, codebook, refiners,
    # decoder), scale k holding l_k tokens of every dimension | joint: one VQ-VAE over all dimensions
    # and one codebook, l_k tokens per scale (this harness's first design)
    tokenizer: str = "per_dimension"
    scales: tuple[int, ...] = (1, 2, 3, 4)  # token-map lengths l_1..l_K, coarse to fine
    latent_dim: int = 8  # C of each token vector (CARP: z_channels = 8)
    codebook_size: int = 512  # V of each codebook, shared by all scales (as in VAR; CARP: 512)
    tokenizer_width: int = 8  # channels of each VQ-VAE's conv stack (CARP's widest: ch * ch_mult[-1] = 8)
    beta: float = 0.25  # commitment weight
    code_similarity: str = "cosine"  # cosine (CARP's using_znorm) | l2 (nearest code, as H3DP's Eq. 2)
    upsample: str = "bicubic"  # bicubic (CARP) | bilinear: codes of scale k up to the latent length
    phi_ratio: float = 0.5  # phi(h) = (1 - r) h + r conv(h) (CARP's quant_resi = 0.5); 1.0: the conv alone
    # --- coarse-to-fine transformer (stage 2) ---
    embed_dim: int = 128
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 4.0
    dropout: float = 0.1
    label_smoothing: float = 0.1
    # --- decoding ---
    decoding: str = "greedy"  # greedy | top_k
    top_k: int = 5
    temperature: float = 1.0

    def __post_init__(self):
        if self.tokenizer not in ("per_dimension", "joint"):
            raise ValueError(f"tokenizer must be per_dimension or joint, got {self.tokenizer!r}")
        if self.code_similarity not in ("cosine", "l2"):
            raise ValueError(f"code_similarity must be cosine or l2, got {self.code_similarity!r}")
        if self.upsample not in ("bicubic", "bilinear"):
            raise ValueError(f"upsample must be bicubic or bilinear, got {self.upsample!r}")
        if not 0.0 <= self.phi_ratio <= 1.0:
            raise ValueError(f"phi_ratio must be in [0, 1], got {self.phi_ratio}")
        if list(self.scales) != sorted(set(self.scales)) or self.scales[0] < 1:
            raise ValueError(f"scales must rise strictly from >= 1, got {self.scales}")
        if self.decoding not in ("greedy", "top_k"):
            raise ValueError(f"decoding must be greedy or top_k, got {self.decoding!r}")
        if self.embed_dim % self.heads:
            raise ValueError("embed_dim must be a multiple of heads")
