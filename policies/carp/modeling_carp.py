"""CARP (Gong et al. 2024): a multi-scale action tokenizer, then a GPT that predicts its token maps
coarse to fine, conditioned on the observation.

Stage 1 (phase `tokenizer`): as in CARP's code, one 1-D conv VQ-VAE per action dimension (run
side by side as grouped convolutions), over the normalised action chunk. Each latent sequence
(C x L, L = l_K) is quantised by VAR's residual scheme across temporal scales l_1..l_K (the quantiser
H3DP uses for images, on a (1, L) map, with CARP's cosine code lookup, bicubic upsampling and
phi(h) = 0.5 h + 0.5 conv(h)): token map r_k has l_k codes per dimension, each of that dimension's
own codebook, ordered position-major (every dimension's code at a position, then the next one).
`tokenizer: joint` is one VQ-VAE over all dimensions with one codebook (l_k codes per scale).

Stage 2 (phase `policy`): with the tokenizer frozen, a transformer with adaptive layer norm (the
observation embedding sets every block's shift, scale and gate) reads [start tokens from the
observation; embeddings of f̂_1 .. f̂_{K-1} resized to l_2 .. l_K] and predicts r_1 .. r_K under a
block-causal mask (scale k sees scales <= k), trained with cross-entropy. Inference decodes the
scales in order, greedily or by top-k sampling, and the tokenizer's decoder turns f̂_K into actions.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies.base import Policy, PolicyContext
from policies.carp.configuration_carp import CARPConfig
from policies.common.multiscale_vq import MultiScaleQuantizer
from policies.common.normalizer import Normalizer
from policies.common.vision import crop_shape, make_encoder
from policies.dp.modeling_dp import encode_observation, image_features


class ResBlock1d(nn.Module):
    def __init__(self, width: int, groups: int, norm_groups: int):
        super().__init__()
        self.block = nn.Sequential(nn.GroupNorm(norm_groups, width), nn.SiLU(),
                                   nn.Conv1d(width, width, 3, 1, 1, groups=groups),
                                   nn.GroupNorm(norm_groups, width), nn.SiLU(),
                                   nn.Conv1d(width, width, 3, 1, 1, groups=groups))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.block(x)


class ActionTokenizer(nn.Module):
    """Action chunk (B, T_p, A) <-> K token maps (B, l_k * G) of G VQ-VAEs: G = A per dimension (group g
    encodes, quantises and decodes action dimension g alone), G = 1 joint."""

    def __init__(self, action_dim: int, horizon: int, config: CARPConfig):
        super().__init__()
        per_dimension = config.tokenizer == "per_dimension"
        g = action_dim if per_dimension else 1
        inputs = 1 if per_dimension else action_dim  # action channels each VQ-VAE reads
        # Per dimension, each VQ-VAE normalises over all its channels (CARP's GroupNorm num_groups = 1).
        norm = g if per_dimension else 8
        width, channels = g * config.tokenizer_width, g * config.latent_dim
        self.groups, self.horizon, self.length, self.channels = g, horizon, config.scales[-1], config.latent_dim
        encoder = [nn.Conv1d(g * inputs, width, 3, 1, 1, groups=g), ResBlock1d(width, g, norm),
                   ResBlock1d(width, g, norm), nn.GroupNorm(norm, width), nn.SiLU(),
                   nn.Conv1d(width, channels, 1, groups=g)]
        decoder = [nn.Conv1d(channels, width, 3, 1, 1, groups=g), ResBlock1d(width, g, norm),
                   ResBlock1d(width, g, norm), nn.GroupNorm(norm, width), nn.SiLU(),
                   nn.Conv1d(width, g * inputs, 3, 1, 1, groups=g)]
        if per_dimension:  # CARP's quant_conv and post_quant_conv on either side of the quantiser
            encoder.append(nn.Conv1d(channels, channels, 3, 1, 1, groups=g))
            decoder.insert(0, nn.Conv1d(channels, channels, 3, 1, 1, groups=g))
        self.encoder, self.decoder = nn.Sequential(*encoder), nn.Sequential(*decoder)
        self.quantizer = MultiScaleQuantizer(g, config.latent_dim, config.codebook_size,
                                             tuple((1, length) for length in config.scales), config.beta,
                                             config.code_similarity, config.upsample, config.phi_ratio)

    def _latent(self, actions: torch.Tensor) -> torch.Tensor:
        """(B, T_p, A) -> (B, G, C, 1, L), the quantiser's (groups, channels, h, w) layout."""
        latent = self.encoder(actions.transpose(1, 2))
        if latent.shape[-1] != self.length:
            latent = F.interpolate(latent, size=self.length, mode="linear", align_corners=False)
        return latent.view(actions.shape[0], self.groups, self.channels, 1, self.length)

    def decode_latent(self, latent: torch.Tensor) -> torch.Tensor:
        """f̂ (B, G, C, 1, L) -> actions (B, T_p, A)."""
        sequence = latent.reshape(latent.shape[0], self.groups * self.channels, self.length)
        if self.length != self.horizon:
            sequence = F.interpolate(sequence, size=self.horizon, mode="linear", align_corners=False)
        return self.decoder(sequence).transpose(1, 2)

    def forward(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
        """-> (reconstruction, VQ-VAE loss, metrics)."""
        out = self.quantizer(self._latent(actions))
        reconstruction = self.decode_latent(out.features[-1])
        mse = F.mse_loss(reconstruction, actions)
        # CARP (like VAR) averages the codebook and commitment terms over the scales (summed over dimensions).
        vq_loss = out.consistency / len(self.quantizer.scales)
        return reconstruction, mse + vq_loss, {"reconstruction_mse": float(mse.detach()), **out.usage}

    @torch.no_grad()
    def tokenize(self, actions: torch.Tensor) -> list[torch.Tensor]:
        """(B, T_p, A) -> [r_1 .. r_K], each (B, l_k * G) code indices, position-major."""
        return [index.flatten(2).transpose(1, 2).flatten(1) for index in self.quantizer(self._latent(actions)).indices]

    def refine(self, k: int, tokens: torch.Tensor) -> torch.Tensor:
        """Scale k's tokens (B, l_k * G) -> their contribution to f̂ (B, G, C, 1, L)."""
        index = tokens.view(tokens.shape[0], -1, self.groups).transpose(1, 2).unsqueeze(2)  # (B, G, 1, l_k)
        return self.quantizer.refine(k, self.quantizer.lookup(index), (1, self.length))

    def resize(self, latent: torch.Tensor, length: int) -> torch.Tensor:
        """f̂ (B, G, C, 1, L) area-resized to `length` -> (B, length * G, C), position-major like the tokens."""
        b = latent.shape[0]
        sequence = F.interpolate(latent.reshape(b, self.groups * self.channels, -1), size=length, mode="area")
        return sequence.view(b, self.groups, self.channels, length).permute(0, 3, 1, 2).reshape(b, -1, self.channels)


class AdaLNBlock(nn.Module):
    """Pre-norm transformer block whose norms' shift/scale and residual gates come from the condition."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False)
        self.attention = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(approximate="tanh"), nn.Dropout(dropout),
                                 nn.Linear(hidden, dim), nn.Dropout(dropout))
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))

    def forward(self, x: torch.Tensor, condition: torch.Tensor, blocked: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(condition).unsqueeze(1).chunk(6, dim=-1)
        h = self.norm1(x) * (1 + scale1) + shift1
        x = x + gate1 * self.attention(h, h, h, attn_mask=blocked, need_weights=False)[0]
        return x + gate2 * self.mlp(self.norm2(x) * (1 + scale2) + shift2)


class CoarseToFineTransformer(nn.Module):
    def __init__(self, condition_dim: int, latent_dim: int, scales: tuple[int, ...], config: CARPConfig):
        super().__init__()
        dim = config.embed_dim
        self.scales = tuple(scales)
        self.condition = nn.Linear(condition_dim, dim)
        self.start = nn.Parameter(torch.zeros(1, scales[0], dim))
        self.token_embedding = nn.Linear(latent_dim, dim)  # f̂_{k-1} resized to l_k -> scale k's inputs
        self.position = nn.Parameter(torch.randn(1, sum(scales), dim) * 0.02)
        level = torch.cat([torch.full((length,), k) for k, length in enumerate(scales)])
        self.register_buffer("level", level, persistent=False)
        self.level_embedding = nn.Embedding(len(scales), dim)
        # True = may not attend: a token sees its own scale and the coarser ones.
        self.register_buffer("blocked", level[None, :] > level[:, None], persistent=False)
        self.blocks = nn.ModuleList([AdaLNBlock(dim, config.heads, config.mlp_ratio, config.dropout)
                                     for _ in range(config.depth)])
        self.head_norm = nn.LayerNorm(dim, elementwise_affine=False)
        self.head_modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 2 * dim))
        self.head = nn.Linear(dim, config.codebook_size)

    def forward(self, observation: torch.Tensor, scale_inputs: list[torch.Tensor]) -> torch.Tensor:
        """observation (B, cond) and f̂_1..f̂_{j-1} resized to l_2..l_j, each (B, l_k, C) ->
        logits (B, l_1 + .. + l_j, V) for the token maps r_1..r_j."""
        condition = self.condition(observation)
        tokens = [self.start.expand(observation.shape[0], -1, -1) + condition.unsqueeze(1)]
        tokens += [self.token_embedding(x) for x in scale_inputs]
        x = torch.cat(tokens, dim=1)
        n = x.shape[1]
        x = x + self.position[:, :n] + self.level_embedding(self.level[:n])
        for block in self.blocks:
            x = block(x, condition, self.blocked[:n, :n])
        shift, scale = self.head_modulation(condition).unsqueeze(1).chunk(2, dim=-1)
        return self.head(self.head_norm(x) * (1 + scale) + shift)


class CARPPolicy(Policy):
    """CARP: multi-scale action tokenizer + coarse-to-fine autoregressive transformer (Gong et al. 2024)."""

    config_class = CARPConfig
    training_phases = ("tokenizer", "policy")

    def __init__(self, config: CARPConfig, context: PolicyContext):
        super().__init__(config, context)
        self.crop_size = crop_shape(context.image_size, config.crop_fraction)
        self.encoder = make_encoder(config.encoder, 3, config.feature_dim, config.encoder_channels)
        proprio = context.proprio_dim if config.use_proprio else 0
        self.tokenizer = ActionTokenizer(context.action_dim, context.pred_horizon, config)
        # The transformer's scale k is l_k positions of G tokens each.
        self.token_lengths = tuple(length * self.tokenizer.groups for length in config.scales)
        self.transformer = CoarseToFineTransformer(context.obs_horizon * (config.feature_dim + proprio),
                                                   config.latent_dim, self.token_lengths, config)
        self.normalizer = Normalizer({"action": context.action_dim, "proprio": context.proprio_dim})
        self.phase = "tokenizer"
        # The transformer learns the live tokenizer's codes: the EMA copy must decode with those too.
        self.ema_excluded = tuple(f"tokenizer.{name}" for name, _ in self.tokenizer.named_parameters())

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return ("rgb", "proprio")

    def fit_normalizer(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        self.normalizer.fit(stats)

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self.train(self.training)

    def phase_parameters(self, phase: str):
        if phase == "tokenizer":
            return self.tokenizer.parameters()
        return [p for name, p in self.named_parameters() if not name.startswith("tokenizer.")]

    def train(self, mode: bool = True):
        super().train(mode)
        if self.phase == "policy":  # frozen: no code restarts, no dropout while the transformer learns
            self.tokenizer.eval()
        return self

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return encode_observation(obs, self.encoder, self.crop_size, self.training, self.normalizer, False,
                                  self.config.use_proprio, self.context.depth_range_m)

    def visual_features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return image_features(obs, self.encoder, self.crop_size, self.training, False, self.context.depth_range_m)

    def scale_inputs(self, tokens: list[torch.Tensor]) -> list[torch.Tensor]:
        """Teacher forcing: [r_1 .. r_{K-1}] -> f̂_1 .. f̂_{K-1} resized to l_2 .. l_K, each (B, l_k * G, C)."""
        accumulated, inputs = 0.0, []
        for k, (index, length) in enumerate(zip(tokens, self.config.scales[1:len(tokens) + 1], strict=True)):
            accumulated = accumulated + self.tokenizer.refine(k, index)
            inputs.append(self.tokenizer.resize(accumulated, length))
        return inputs

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        actions = self.normalizer.normalize("action", batch["action"].float())
        if self.phase == "tokenizer":
            _, loss, metrics = self.tokenizer(actions)
            return loss, {"loss": float(loss.detach()), **metrics}
        with torch.no_grad():
            tokens = self.tokenizer.tokenize(actions)
            inputs = self.scale_inputs(tokens[:-1])
        logits = self.transformer(self.encode(batch), inputs)
        targets = torch.cat(tokens, dim=1)
        loss = F.cross_entropy(logits.flatten(0, 1), targets.flatten(), label_smoothing=self.config.label_smoothing)
        accuracy = (logits.argmax(-1) == targets).float().mean()
        return loss, {"loss": float(loss.detach()), "token_accuracy": float(accuracy)}

    def _pick(self, logits: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        if self.config.decoding == "greedy":
            return logits.argmax(-1)
        values, candidates = (logits / self.config.temperature).topk(self.config.top_k, dim=-1)
        choice = torch.multinomial(values.softmax(-1).flatten(0, 1), 1, generator=generator)
        return candidates.flatten(0, 1).gather(1, choice).view(logits.shape[:-1])

    @torch.no_grad()
    def predict_tokens(self, obs: dict[str, torch.Tensor],
                       generator: torch.Generator | None = None) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Decode r_1 .. r_K coarse to fine -> (token maps, f̂_K)."""
        observation = self.encode(obs)
        accumulated, inputs, tokens = 0.0, [], []
        for k, length in enumerate(self.token_lengths):
            logits = self.transformer(observation, inputs)[:, -length:]
            tokens.append(self._pick(logits, generator))
            accumulated = accumulated + self.tokenizer.refine(k, tokens[-1])
            if k + 1 < len(self.config.scales):
                inputs.append(self.tokenizer.resize(accumulated, self.config.scales[k + 1]))
        return tokens, accumulated

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        _, latent = self.predict_tokens(obs)
        return self.normalizer.unnormalize("action", self.tokenizer.decode_latent(latent))
