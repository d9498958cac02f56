"""Schedulers and the one sampling loop: occupancy inpainting with classifier-free guidance.

Values live in [-1, 1]: +1 occupied, -1 free or unknown (x = 2 * occ - 1).
"""

from __future__ import annotations

import warnings

import torch
from diffusers import DDIMScheduler, DDPMScheduler, DPMSolverMultistepScheduler
from diffusers.schedulers.scheduling_utils import SchedulerMixin

from scenesense_explore.predictor.config import PRECISIONS, SAMPLERS, NoiseScheduleConfig
from scenesense_explore.predictor.model import OccupancyDenoiser


class _ClampedDPMSolver(DPMSolverMultistepScheduler):
    """DPM-Solver++ whose x0 thresholding is a plain clamp to [-1, 1].

    With ``sample_max_value=1`` diffusers' dynamic thresholding always reduces to this clamp, but
    computes a per-step quantile first (a sort, ~15 % of a lean prediction on the CPU).
    """

    def _threshold_sample(self, sample: torch.Tensor) -> torch.Tensor:
        return sample.clamp(-1.0, 1.0)


def training_scheduler(schedule: NoiseScheduleConfig) -> DDPMScheduler:
    """The DDPM schedule used to noise training samples."""
    return DDPMScheduler(**schedule.scheduler_kwargs())


def make_scheduler(schedule: NoiseScheduleConfig, sampler: str) -> SchedulerMixin:
    """A fresh inference scheduler (they are stateful: one per sampling run)."""
    kwargs = schedule.scheduler_kwargs()
    if sampler == "ddpm":
        return DDPMScheduler(**kwargs)
    if sampler == "ddim":
        return DDIMScheduler(**kwargs, timestep_spacing="trailing")
    if sampler == "dpmsolver++":
        # Clamping the x0 estimate to [-1, 1] keeps few-step solves inside the data range.
        return _ClampedDPMSolver(
            **kwargs,
            algorithm_type="dpmsolver++",
            solver_order=2,
            thresholding=True,
            sample_max_value=1.0,
            timestep_spacing="trailing",
        )
    raise ValueError(f"unknown sampler {sampler!r}; choose from {SAMPLERS}")


def autocast(device: torch.device, precision: str) -> torch.autocast:
    """The autocast context of a precision (float32: disabled)."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bfloat16")


def _guided_noise(
    model: OccupancyDenoiser,
    x: torch.Tensor,
    t: torch.Tensor,
    tokens: torch.Tensor | None,
    guidance: float,
    map_channels: torch.Tensor | None,
) -> torch.Tensor:
    """Noise estimate. ``tokens`` as prepared by :func:`_guidance_tokens`: None (the
    unconditional estimate), the conditioning tokens (s = 1), or conditioning and null tokens
    stacked, for eps = eps_null + s * (eps_cond - eps_null) in one batch. ``map_channels``
    are handed to ``map_input`` models (None for the others)."""
    if tokens is None:
        # unconditional net, or a conditional one given its null token
        return model(x, t, map_channels=map_channels)
    if guidance == 1.0:
        return model(x, t, tokens, map_channels=map_channels)
    both = None if map_channels is None else torch.cat([map_channels, map_channels])
    cond, uncond = model(torch.cat([x, x]), t, tokens, map_channels=both).chunk(2)
    return uncond + guidance * (cond - uncond)


def _guidance_tokens(
    model: OccupancyDenoiser, tokens: torch.Tensor | None, guidance: float
) -> torch.Tensor | None:
    """The tokens every denoising step uses, built once per sampling loop."""
    if tokens is None or guidance == 0.0:
        return None
    if guidance == 1.0:
        return tokens
    return torch.cat([tokens, model.null_tokens(len(tokens), tokens.shape[1])])


@torch.inference_mode()
def sample_occupancy(
    model: OccupancyDenoiser,
    observed: torch.Tensor,
    *,
    sampler: str,
    steps: int,
    generator: torch.Generator,
    tokens: torch.Tensor | None = None,
    guidance: float = 1.0,
    inpaint: bool = True,
    precision: str | None = None,
) -> torch.Tensor:
    """Sample (B, 23, 40, 40) grids in [-1, 1] given observations in {-1 unknown, 0 free, 1 occ}.

    The paper's occupancy inpainting: before every denoising step, observed-occupied voxels are set
    to a forward-noised +1 and observed-free voxels to a forward-noised -1 at the current step's
    noise level; after the last step the clean observed values are written back, so observed space
    is never changed. ``map_input`` models also read the observation at every step.
    ``inpaint=False`` (the paper's ablation only) ignores the observation. ``precision``
    (default: the model config's) is the denoiser's number format: a float32 model runs under
    autocast in bfloat16, a model whose weights are bfloat16 (``Predictor.denoiser``) runs as
    it is. The loop itself stays float32.
    """
    # a denoiser without parameters (an exact one, in tests) counts as float32
    weights = next(model.parameters(), torch.empty(0)).dtype
    precision = precision or ("bfloat16" if weights == torch.bfloat16 else model.config.precision)
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; choose from {PRECISIONS}")
    if weights != torch.float32 and (weights, precision) != (torch.bfloat16, "bfloat16"):
        name = str(weights).removeprefix("torch.")
        raise ValueError(f"this denoiser's weights are {name}: it cannot run in {precision}")
    # float32 weights run bfloat16 under autocast; bfloat16 weights run as they are
    autocast_precision = precision if weights == torch.float32 else "float32"
    scheduler = make_scheduler(model.config.schedule, sampler)
    device = observed.device
    with warnings.catch_warnings():
        # diffusers' DPM-Solver calls np.array on a tensor, which numpy 2 flags; harmless.
        warnings.filterwarnings("ignore", "__array__ implementation", DeprecationWarning)
        scheduler.set_timesteps(steps, device=device)
    known = observed >= 0
    clean = torch.where(observed == 1, 1.0, -1.0)
    shape, batch = observed.shape, observed.shape[0]
    x = torch.randn(shape, generator=generator, device=device) * scheduler.init_noise_sigma
    # the denoiser's inputs in its weights' number format and, on the CPU, its NHWC layout
    layout = torch.channels_last if device.type == "cpu" else torch.contiguous_format
    tokens = _guidance_tokens(model, tokens, guidance)
    if tokens is not None:
        tokens = tokens.to(weights)
    map_channels = None
    if model.config.map_input:  # the ablation without inpainting observes nothing
        map_channels = model.map_channels(observed if inpaint else torch.full_like(observed, -1))
        map_channels = map_channels.to(weights, memory_format=layout)
    for t in scheduler.timesteps:
        if inpaint:
            noise = torch.randn(shape, generator=generator, device=device)
            x = torch.where(known, scheduler.add_noise(clean, noise, t.expand(batch)), x)
        model_x = scheduler.scale_model_input(x, t).to(weights, memory_format=layout)
        with autocast(device, autocast_precision):
            eps = _guided_noise(model, model_x, t, tokens, guidance, map_channels)
        x = scheduler.step(eps.float(), t, x, generator=generator).prev_sample
    return torch.where(known, clean, x) if inpaint else x
