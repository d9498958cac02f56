"""Typed model configurations and the two presets (``paper`` and ``lean``).

A config fully describes a denoiser and its noise schedule, is saved as JSON beside the weights,
and is all that is needed to rebuild the network before loading its tensors.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from scenesense_explore.mapping import PAPER_CROP_SHAPE, MapConfig

GRID_SHAPE: tuple[int, int, int] = PAPER_CROP_SHAPE  # [x, y, z] voxels of one local map
VOXEL_SIZE_M = MapConfig.voxel_size
CROP_EXTENT_M: tuple[float, float, float] = tuple(n * VOXEL_SIZE_M for n in GRID_SHAPE)  # type: ignore[assignment]
SAMPLERS: tuple[str, ...] = ("ddpm", "ddim", "dpmsolver++")
# Steps used when a sampler other than the config's own is asked for without a step count.
DEFAULT_STEPS: dict[str, int] = {"ddpm": 30, "ddim": 10, "dpmsolver++": 6}
# Number formats of the denoiser's convolutions and matrix products (a bfloat16 cast copy of
# the weights; the sampler's arithmetic stays float32). A bfloat16 checkpoint runs bfloat16
# only where the CPU computes it natively (AVX-512 BF16 or AMX, ``hardware.bfloat16_native``);
# elsewhere it is emulated, about 5x slower than float32 in the planner's call on an
# AVX2-capped host, so float32 runs there. With AVX-512 BF16 and no AMX, float32 measured
# faster still (0.66 s against 0.95 s for the call): see benchmarks/predictor.py --compare-paths.
PRECISIONS: tuple[str, ...] = ("float32", "bfloat16")
PRESETS: tuple[str, ...] = ("lean", "lean-map", "paper")


@dataclass(frozen=True)
class UNetConfig:
    """The 2D U-Net over the height-as-channels grid (diffusers blocks).

    ``attention[i]`` puts attention in resolution level ``i`` (40x40, 20x20, ...): self-attention
    for an unconditional net, self- plus cross-attention for a conditional one. The up path mirrors
    the down path; the middle block always has attention.
    """

    block_out_channels: tuple[int, ...]
    attention: tuple[bool, ...]
    layers_per_block: int = 2
    attention_head_dim: int = 64
    norm_num_groups: int = 32

    def validate(self) -> None:
        """Raise ValueError for a layout diffusers would reject or the 40x40 grid cannot take."""
        if len(self.block_out_channels) != len(self.attention) or not self.block_out_channels:
            raise ValueError("block_out_channels and attention need the same, non-zero length")
        if GRID_SHAPE[0] % 2 ** (len(self.block_out_channels) - 1):
            raise ValueError(f"{len(self.block_out_channels)} levels do not divide the 40x40 grid")
        last = len(self.block_out_channels) - 1
        for i, (ch, att) in enumerate(zip(self.block_out_channels, self.attention, strict=True)):
            if ch % self.norm_num_groups:
                raise ValueError(
                    f"{ch} channels are not divisible by {self.norm_num_groups} groups"
                )
            if (att or i == last) and ch % self.attention_head_dim:
                raise ValueError(
                    f"{ch} channels are not divisible by head dim {self.attention_head_dim}"
                )
        if self.layers_per_block < 1:
            raise ValueError("layers_per_block must be >= 1")


@dataclass(frozen=True)
class PointEncoderConfig:
    """PointNet++-style set abstraction over the RGB-D point cloud (xyz + rgb).

    The cloud is subsampled to ``num_points``; level ``i`` picks ``centroids[i]`` centres (farthest
    point sampling or a random subset), groups each centre's ``neighbours[i]`` nearest points, runs
    the shared MLP ``mlps[i]`` on them and max-pools. Every first-level centre becomes one token:
    its feature concatenated with the features of its nearest centre at each deeper level.
    """

    num_points: int = 1024
    centroids: tuple[int, ...] = (256, 64)
    neighbours: tuple[int, ...] = (16, 16)
    mlps: tuple[tuple[int, ...], ...] = ((32, 64), (64, 128))
    sampling: str = "fps"  # "fps" or "random"

    @property
    def num_tokens(self) -> int:
        """Tokens handed to cross-attention."""
        return self.centroids[0]

    def validate(self) -> None:
        """Raise ValueError for inconsistent levels."""
        n = len(self.centroids)
        if n == 0 or len(self.neighbours) != n or len(self.mlps) != n:
            raise ValueError("centroids, neighbours and mlps need the same, non-zero length")
        if any(not mlp for mlp in self.mlps):
            raise ValueError("every set-abstraction level needs at least one MLP layer")
        previous = self.num_points
        for m, k in zip(self.centroids, self.neighbours, strict=True):
            if not 1 <= m <= previous or not 1 <= k <= previous:
                raise ValueError(
                    f"level with {m} centroids and {k} neighbours cannot follow {previous} points"
                )
            previous = m
        if self.sampling not in ("fps", "random"):
            raise ValueError(f"sampling must be 'fps' or 'random', not {self.sampling!r}")


@dataclass(frozen=True)
class NoiseScheduleConfig:
    """The DDPM training schedule every sampler is derived from."""

    num_train_timesteps: int = 1000
    beta_start: float = 1e-4
    beta_end: float = 0.02
    beta_schedule: str = "linear"
    prediction_type: str = "epsilon"

    def scheduler_kwargs(self) -> dict[str, Any]:
        """Keyword arguments shared by every diffusers scheduler built from this schedule."""
        return asdict(self)


@dataclass(frozen=True)
class PredictorConfig:
    """One denoiser: U-Net, optional point-cloud encoder, schedule and inference defaults."""

    name: str
    unet: UNetConfig
    encoder: PointEncoderConfig | None = None  # None: unconditional (inpainting only)
    cross_attention_dim: int = 128
    schedule: NoiseScheduleConfig = field(default_factory=NoiseScheduleConfig)
    sampler: str = "ddpm"
    steps: int = 30
    guidance: float = 3.0
    cond_dropout: float = 0.1
    # eps = sqrt(1 - alpha_bar_t) * x_t + U-Net(x_t): the best linear guess of the noise is wired
    # in, so a net whose full-resolution level is barely wider than the 23 height channels need
    # not learn to copy 23 channels of noise through itself (it then predicts alpha_t * v).
    noise_skip: bool = False
    # The observed map as input, as masked-generation U-Nets take their mask and masked image:
    # two more groups of 23 channels (observed occupied, observed free) beside the noised grid,
    # so the net sees what is known at every step instead of only through inpainting.
    map_input: bool = False
    precision: str = "float32"  # inference number format, one of PRECISIONS
    samples: int = 4  # K, the samples drawn and voted per prediction

    @property
    def in_channels(self) -> int:
        """Channels the U-Net reads: the noised grid, plus the observed map's two groups."""
        return GRID_SHAPE[2] * (3 if self.map_input else 1)

    @property
    def conditional(self) -> bool:
        """Whether the model takes an RGB-D point cloud."""
        return self.encoder is not None

    def validate(self) -> PredictorConfig:
        """Raise ValueError for an inconsistent config; return self for chaining."""
        self.unet.validate()
        if self.encoder is not None:
            self.encoder.validate()
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; choose from {SAMPLERS}")
        if not 1 <= self.steps <= self.schedule.num_train_timesteps:
            raise ValueError(f"steps must be in [1, {self.schedule.num_train_timesteps}]")
        if self.precision not in PRECISIONS:
            raise ValueError(f"unknown precision {self.precision!r}; choose from {PRECISIONS}")
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1:
            raise ValueError(f"samples must be an integer >= 1, got {self.samples!r}")
        if not 0.0 <= self.cond_dropout < 1.0:
            raise ValueError("cond_dropout must be in [0, 1)")
        if self.cross_attention_dim < 1:
            raise ValueError("cross_attention_dim must be >= 1")
        return self

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PredictorConfig:
        """Rebuild from :meth:`to_dict` output; unknown or missing keys raise ValueError."""
        try:
            unet = _build(UNetConfig, data["unet"])
            enc = data.get("encoder")
            encoder = None if enc is None else _build(PointEncoderConfig, enc)
            schedule = _build(NoiseScheduleConfig, data.get("schedule", {}))
            rest = {k: v for k, v in data.items() if k not in ("unet", "encoder", "schedule")}
            return _build(cls, rest, unet=unet, encoder=encoder, schedule=schedule).validate()
        except (KeyError, TypeError) as exc:
            raise ValueError(f"invalid predictor config: {exc}") from exc


def _build(cls: type, data: dict[str, Any], **extra: Any) -> Any:
    """Instantiate a dataclass from JSON data, turning lists back into tuples."""
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys: {sorted(unknown)}")
    values = {k: _tuplify(v) for k, v in data.items()}
    values.update(extra)
    return cls(**values)


def _tuplify(value: Any) -> Any:
    return tuple(_tuplify(v) for v in value) if isinstance(value, list) else value


PAPER_ENCODER = PointEncoderConfig(
    num_points=4096,
    centroids=(2048, 1024, 512, 256),
    neighbours=(32, 32, 32, 32),
    mlps=((32, 32, 64), (64, 64, 128), (128, 128, 256), (256, 256, 512)),
    sampling="fps",
)
LEAN_ENCODER = PointEncoderConfig(
    num_points=1024,
    centroids=(256, 64),
    neighbours=(16, 16),
    mlps=((32, 64), (64, 128)),
    sampling="random",
)


def preset(name: str, conditioning: bool | None = None) -> PredictorConfig:
    """The ``paper`` or ``lean`` config; ``conditioning`` overrides the preset's own choice.

    ``paper`` is the SceneSense network (136 M parameters with its encoder, conditional, DDPM 30
    steps, guidance 3). ``lean``, the default, was chosen by measurement for the 0.5 s (K = 4)
    CPU budget: an unconditional 2.75 M-parameter U-Net (32-64-128 channels, one ResNet per
    level, self-attention only at 10x10, with ``noise_skip``) sampled by 6 DPM-Solver++ steps
    (~0.22 s on 2 threads, ~0.35 s on 1). ``lean`` with ``conditioning=True`` adds a small point
    encoder and cross-attention at 10x10 only; guidance doubles its batch (~0.45 s on 2 threads).
    ``lean-map`` is ``lean`` that also reads the observed map (``map_input``).
    """
    if name == "paper":
        config = PredictorConfig(
            name="paper",
            unet=UNetConfig(
                block_out_channels=(128, 256, 512, 512),
                attention=(True, True, True, False),
                layers_per_block=2,
                attention_head_dim=64,
                norm_num_groups=32,
            ),
            encoder=PAPER_ENCODER,
            cross_attention_dim=128,
            sampler="ddpm",
            steps=30,
            guidance=3.0,
        )
        default_conditioning = True
    elif name in ("lean", "lean-map"):
        config = PredictorConfig(
            name=name,
            unet=UNetConfig(
                block_out_channels=(32, 64, 128),
                attention=(False, False, True),
                layers_per_block=1,
                attention_head_dim=32,
                norm_num_groups=8,
            ),
            encoder=None,
            cross_attention_dim=64,
            sampler="dpmsolver++",
            steps=6,
            guidance=1.0,
            noise_skip=True,
            map_input=name == "lean-map",
        )
        default_conditioning = False
    else:
        raise ValueError(f"unknown preset {name!r}; choose from {PRESETS}")
    if conditioning is None or conditioning == default_conditioning:
        return config.validate()
    if conditioning:
        encoder = PAPER_ENCODER if name == "paper" else LEAN_ENCODER
        return replace(config, name=f"{name}-cond", encoder=encoder, guidance=3.0).validate()
    return replace(config, name=f"{name}-uncond", encoder=None, guidance=1.0).validate()
