"""The denoiser: a diffusers 2D U-Net over height-as-channels grids, plus the optional encoder."""

from __future__ import annotations

import numpy as np
import torch
from diffusers import DDPMScheduler, UNet2DConditionModel, UNet2DModel
from torch import nn

from scenesense_explore.predictor.config import GRID_SHAPE, PredictorConfig
from scenesense_explore.predictor.encoder import PointSetEncoder


def _unet(config: PredictorConfig) -> nn.Module:
    """Build the U-Net the config describes: UNet2DModel, or UNet2DConditionModel if conditional."""
    u = config.unet
    prefix = "CrossAttn" if config.conditional else "Attn"
    down = tuple(f"{prefix}DownBlock2D" if a else "DownBlock2D" for a in u.attention)
    up = tuple(f"{prefix}UpBlock2D" if a else "UpBlock2D" for a in reversed(u.attention))
    common = dict(
        sample_size=GRID_SHAPE[0],
        in_channels=config.in_channels,
        out_channels=GRID_SHAPE[2],
        down_block_types=down,
        up_block_types=up,
        block_out_channels=u.block_out_channels,
        layers_per_block=u.layers_per_block,
        norm_num_groups=u.norm_num_groups,
    )
    if config.conditional:
        # diffusers' UNet2DConditionModel reads attention_head_dim as the number of heads.
        heads = tuple(max(1, ch // u.attention_head_dim) for ch in u.block_out_channels)
        return UNet2DConditionModel(
            **common, cross_attention_dim=config.cross_attention_dim, attention_head_dim=heads
        )
    return UNet2DModel(**common, attention_head_dim=u.attention_head_dim)


class OccupancyDenoiser(nn.Module):
    """Predicts the noise in (B, 23, 40, 40) noised occupancy, optionally given point tokens."""

    def __init__(self, config: PredictorConfig) -> None:
        super().__init__()
        self.config = config.validate()
        self.unet = _unet(config)
        self.encoder: PointSetEncoder | None = None
        if config.encoder is not None:
            self.encoder = PointSetEncoder(config.encoder, config.cross_attention_dim)
            # Classifier-free guidance's "no conditioning" input, learned during dropout.
            self.null_token = nn.Parameter(torch.zeros(1, 1, config.cross_attention_dim))
        if config.noise_skip:
            alpha_bar = DDPMScheduler(**config.schedule.scheduler_kwargs()).alphas_cumprod
            self.register_buffer("skip_scale", (1 - alpha_bar).sqrt(), persistent=False)

    def null_tokens(self, batch: int, length: int = 1) -> torch.Tensor:
        """(batch, length, D) copies of the null token (any length attends to the same value)."""
        return self.null_token.expand(batch, length, -1)

    def encode(
        self,
        points: torch.Tensor,
        has_points: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """(B, N, 6) points -> (B, T, D) tokens; rows with ``has_points`` False get null tokens."""
        if self.encoder is None:
            raise ValueError("this model is unconditional: it takes no point cloud")
        tokens = self.encoder(points, generator)
        if has_points is not None:
            null = self.null_tokens(len(tokens), tokens.shape[1])
            tokens = torch.where(has_points.view(-1, 1, 1), tokens, null)
        return tokens

    def map_channels(self, observed: torch.Tensor) -> torch.Tensor:
        """The observed map (B, 23, 40, 40; -1 unknown, 0 free, 1 occupied) as the two input
        channel groups of a ``map_input`` model (observed occupied, observed free); constant
        over a sampling run, so the sampler builds it once."""
        occupied, free = observed == 1, observed == 0
        return torch.cat([occupied, free], dim=1).to(torch.float32)

    def forward(
        self,
        sample: torch.Tensor,
        timestep: torch.Tensor,
        tokens: torch.Tensor | None = None,
        map_channels: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Noise prediction for ``sample`` at ``timestep``; conditional models need ``tokens``,
        ``map_input`` models the observed map as :meth:`map_channels`."""
        net_input = sample
        if self.config.map_input:
            if map_channels is None or map_channels.shape[1] != 2 * sample.shape[1]:
                raise ValueError("this model reads the observed map: pass map_channels(observed)")
            net_input = torch.cat([sample, map_channels.to(sample.dtype)], dim=1)
        if self.encoder is None:
            out = self.unet(net_input, timestep).sample
        else:
            if tokens is None:
                tokens = self.null_tokens(len(sample))
            out = self.unet(net_input, timestep, encoder_hidden_states=tokens).sample
        if self.config.noise_skip:
            out = out + self.skip_scale[timestep].reshape(-1, 1, 1, 1) * sample
        return out


def build_model(config: PredictorConfig, seed: int | None = None) -> OccupancyDenoiser:
    """A freshly initialised denoiser; ``seed`` makes the initial weights reproducible."""
    if seed is None:
        return OccupancyDenoiser(config)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return OccupancyDenoiser(config)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))


def to_model_layout(grids: np.ndarray) -> np.ndarray:
    """(..., 40, 40, 23) [x, y, z] arrays -> (..., 23, 40, 40) [z, x, y], height as channels."""
    return np.moveaxis(grids, -1, -3)


def from_model_layout(grids: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_model_layout`."""
    return np.moveaxis(grids, -3, -1)


def pick_device(device: str | torch.device | None = None) -> torch.device:
    """``device`` if given, else CUDA when available, else the CPU."""
    if device is not None:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
