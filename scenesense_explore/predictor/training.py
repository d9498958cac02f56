"""Training: MSE on the noise, AdamW, cosine schedule with warm-up, exactly resumable checkpoints.

Layout of ``out_dir``: ``checkpoints/step_XXXXXXXX/`` (model + optimizer, LR schedule, step and RNG
state, all safetensors + JSON), ``loss_log.csv`` and, at the end, ``model/`` (a checkpoint that
``Predictor.load`` reads).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDPMScheduler
from diffusers.optimization import get_cosine_schedule_with_warmup
from safetensors.torch import save_file
from tqdm.auto import tqdm

from scenesense_explore.predictor.checkpoint import (
    WEIGHTS_FILE,
    CheckpointError,
    load_state,
    read_config,
    read_tensors,
    save_checkpoint,
)
from scenesense_explore.predictor.config import GRID_SHAPE, PRECISIONS, PredictorConfig
from scenesense_explore.predictor.config import preset as preset_config
from scenesense_explore.predictor.data import OccupancyData, augment_batch, load_shards
from scenesense_explore.predictor.model import (
    OccupancyDenoiser,
    build_model,
    pick_device,
    to_model_layout,
)
from scenesense_explore.predictor.sampling import autocast, training_scheduler
from scenesense_explore.predictor.scores import BAND_LAYERS

STATE_TENSORS = "training_state.safetensors"
STATE_JSON = "training_state.json"  # written last: its presence marks a complete checkpoint
LOG_FILE = "loss_log.csv"


@dataclass
class TrainResult:
    """What a :func:`train` call did."""

    out_dir: Path
    model_dir: Path
    step: int  # the step the run has reached (== the requested steps)
    start_step: int  # where this call started (> 0 when it resumed)
    losses: list[float] = field(default_factory=list)  # per-step losses of this call
    wall_s: float = 0.0  # training time over all calls of this run
    device: str = "cpu"


@dataclass
class Batch:
    """One augmented training batch in the model's layout."""

    x0: torch.Tensor  # (B, 23, 40, 40) ground truth in {-1, 1}
    points: torch.Tensor | None  # (B, N, 6) clouds of a conditional model
    observed: torch.Tensor | None  # (B, 23, 40, 40) int8 running maps, when the run needs them


def diffusion_loss(
    model: OccupancyDenoiser,
    noise_scheduler: DDPMScheduler,
    x0: torch.Tensor,
    generator: torch.Generator,
    tokens: torch.Tensor | None = None,
    observed: torch.Tensor | None = None,
    known_weight: float = 1.0,
    band_weight: float = 1.0,
) -> torch.Tensor:
    """MSE between true and predicted noise at uniformly drawn timesteps (the DDPM objective).

    With ``observed`` maps, ``map_input`` models read them, and the squared error of the voxels
    they observed weighs ``known_weight`` against 1 for the unknown ones (the sampler
    inpaints observed voxels anyway, so their error matters less). The error of the robot's
    height band (``BAND_LAYERS``, what a ground robot plans on) weighs ``band_weight`` against
    1 for the layers above and below it."""
    noise = torch.randn(x0.shape, generator=generator, device=x0.device)
    t = torch.randint(
        0,
        noise_scheduler.config.num_train_timesteps,
        (len(x0),),
        generator=generator,
        device=x0.device,
    )
    noisy = noise_scheduler.add_noise(x0, noise, t)
    channels = model.map_channels(observed) if model.config.map_input else None
    estimate = model(noisy, t, tokens, map_channels=channels).float()
    weigh_known = observed is not None and known_weight != 1.0
    if not weigh_known and band_weight == 1.0:
        return F.mse_loss(estimate, noise)
    if weigh_known:
        weight = torch.where(observed >= 0, known_weight, 1.0).to(x0.dtype)
    else:
        weight = torch.ones_like(x0)
    weight[:, BAND_LAYERS] *= band_weight
    return ((estimate - noise).square() * weight).sum() / weight.sum()


def make_batch(
    data: OccupancyData,
    config: PredictorConfig,
    batch_size: int,
    rng: np.random.Generator,
    device: torch.device,
    with_maps: bool = False,
) -> Batch:
    """A random batch, each sample under its own flip/rotation (maps and points alike)."""
    idx = rng.choice(len(data), size=batch_size, replace=len(data) < batch_size)
    points = data.clouds(idx, config.encoder.num_points, rng) if config.encoder else None
    grids = data.gt(idx).astype(np.int8)
    if with_maps:  # augmented together: ground truth and map stacked along the height axis
        grids = np.concatenate([grids, data.local_maps(idx)], axis=-1)
    grids, points = augment_batch(grids, points, rng)
    grids = to_model_layout(grids)
    height = GRID_SHAPE[2]
    x0 = torch.from_numpy(np.ascontiguousarray(grids[:, :height], dtype=np.float32) * 2 - 1)
    observed = None
    if with_maps:
        observed = torch.from_numpy(np.ascontiguousarray(grids[:, height:])).to(device)
    pts = None if points is None else torch.from_numpy(points).to(device)
    return Batch(x0.to(device), pts, observed)


def train(
    data_dir: str | Path,
    preset: str | PredictorConfig = "lean",
    out_dir: str | Path = "runs/predictor",
    *,
    steps: int = 20_000,
    batch_size: int = 16,
    lr: float = 1e-4,
    warmup: int = 500,
    seed: int = 0,
    device: str | torch.device | None = None,
    resume: bool = True,
    log_every: int = 50,
    checkpoint_every: int = 1000,
    keep_checkpoints: int = 2,
    conditioning: bool | None = None,
    known_weight: float = 1.0,
    band_weight: float = 1.0,
    weight_decay: float = 1e-2,
    max_grad_norm: float = 1.0,
    progress: bool = True,
    metadata: dict[str, Any] | None = None,
    precision: str = "float32",
    init_from: str | Path | None = None,
) -> TrainResult:
    """Train a preset (or a given config) on the shards in ``data_dir``; resumes by default.

    Resuming continues bit-exactly from the newest complete checkpoint in ``out_dir`` (same
    config required). ``resume=False`` deletes earlier checkpoints and the loss log of ``out_dir``.
    ``known_weight`` weighs the loss of the voxels the recorded running map had observed (1:
    plain MSE), ``band_weight`` the loss of the robot's height band against the layers
    outside it. ``metadata`` is stored in the final checkpoint's config.json (e.g. the command
    that ran). ``precision="bfloat16"`` runs the forward pass under autocast (weights,
    gradients and optimizer stay float32). ``init_from``: a checkpoint directory whose weights
    start a fresh run (fine-tuning or a longer schedule after a finished one; ignored when the
    run resumes from its own checkpoint).
    """
    if steps < 1 or batch_size < 1 or log_every < 1 or checkpoint_every < 1:
        raise ValueError("steps, batch_size, log_every and checkpoint_every must be >= 1")
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; choose from {PRECISIONS}")
    if not 0.0 <= known_weight <= 1.0:
        raise ValueError(f"known_weight must lie in [0, 1], got {known_weight}")
    if not (math.isfinite(band_weight) and band_weight > 0):
        raise ValueError(f"band_weight must be a finite number > 0, got {band_weight}")
    if isinstance(preset, PredictorConfig):
        config = preset.validate()
    else:
        config = preset_config(preset, conditioning)
    out_dir = Path(out_dir)
    ckpt_root = out_dir / "checkpoints"
    with_maps = config.map_input or known_weight != 1.0
    data = load_shards(data_dir, with_points=config.conditional, with_maps=with_maps)
    dev = pick_device(device)

    model = build_model(config, seed=seed).to(dev).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    lr_schedule = get_cosine_schedule_with_warmup(optimizer, warmup, steps)
    noise_scheduler = training_scheduler(config.schedule)
    rng = np.random.default_rng(seed)
    generator = torch.Generator(dev).manual_seed(seed)

    start, elapsed = 0, 0.0
    latest = latest_checkpoint(out_dir) if resume else None
    if latest is not None:
        start, elapsed = _restore(latest, model, optimizer, lr_schedule, rng, generator, config)
        if start > steps:
            raise ValueError(f"{latest} is already at step {start}, past the {steps} asked for")
    else:
        if not resume:
            shutil.rmtree(ckpt_root, ignore_errors=True)
            (out_dir / LOG_FILE).unlink(missing_ok=True)
        if init_from is not None:
            load_state(model, read_tensors(Path(init_from) / WEIGHTS_FILE), init_from)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = _CsvLog(out_dir / LOG_FILE, start)

    hyper = dict(
        steps=steps,
        batch_size=batch_size,
        lr=lr,
        warmup=warmup,
        seed=seed,
        known_weight=known_weight,
        band_weight=band_weight,
        weight_decay=weight_decay,
        max_grad_norm=max_grad_norm,
        precision=precision,
        init_from=None if init_from is None else str(init_from),
    )
    losses: list[float] = []
    window: list[float] = []
    bar = tqdm(total=steps, initial=start, disable=not progress, desc=f"train {config.name}")
    t0 = time.perf_counter()
    try:
        for step in range(start + 1, steps + 1):
            batch = make_batch(data, config, batch_size, rng, dev, with_maps)
            tokens = None
            with autocast(dev, precision):
                if batch.points is not None:
                    keep = torch.rand(len(batch.x0), generator=generator, device=dev)
                    tokens = model.encode(batch.points, keep >= config.cond_dropout, generator)
                loss = diffusion_loss(
                    model,
                    noise_scheduler,
                    batch.x0,
                    generator,
                    tokens,
                    batch.observed,
                    known_weight,
                    band_weight,
                )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), max_grad_norm)
            optimizer.step()
            lr_schedule.step()
            losses.append(loss.item())
            window.append(losses[-1])
            bar.update(1)
            if step % log_every == 0 or step == steps:
                now = elapsed + time.perf_counter() - t0
                log.writerow(
                    [
                        step,
                        f"{np.mean(window):.6f}",
                        f"{lr_schedule.get_last_lr()[0]:.3e}",
                        f"{now:.1f}",
                    ]
                )
                bar.set_postfix(loss=f"{np.mean(window):.4f}")
                window = []
            if step % checkpoint_every == 0 or step == steps:
                now = elapsed + time.perf_counter() - t0
                _save(ckpt_root, step, model, optimizer, lr_schedule, rng, generator, now, hyper)
                _prune(ckpt_root, keep_checkpoints)
    finally:
        bar.close()
        log.close()
    wall = elapsed + time.perf_counter() - t0
    final = dict(
        hyper,
        preset=config.name,
        device=str(dev),
        train_samples=len(data),
        data_dir=str(data_dir),
        wall_s=round(wall, 1),
        **(metadata or {}),
    )
    if losses:
        final["final_loss"] = float(np.mean(losses[-min(len(losses), log_every) :]))
    model_dir = save_checkpoint(out_dir / "model", model.eval(), config, final)
    return TrainResult(out_dir, model_dir, steps, start, losses, wall, str(dev))


class _CsvLog:
    """Append-only CSV loss log that forgets rows past the step a run resumes from."""

    def __init__(self, path: Path, start: int) -> None:
        rows = []
        if path.is_file() and start > 0:
            with path.open(newline="") as f:
                rows = [r for r in csv.reader(f) if r and r[0].isdigit() and int(r[0]) <= start]
        self._file = path.open("w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerows([["step", "loss", "lr", "elapsed_s"], *rows])
        self._file.flush()

    def writerow(self, row: list) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def complete_checkpoints(root: Path) -> list[Path]:
    """Complete checkpoints under ``root``, oldest first."""
    return sorted(p for p in root.glob("step_*") if (p / STATE_JSON).is_file())


def latest_checkpoint(out_dir: str | Path) -> Path | None:
    """The newest complete training checkpoint under ``out_dir/checkpoints``, if any."""
    done = complete_checkpoints(Path(out_dir) / "checkpoints")
    return done[-1] if done else None


def _save(
    root: Path,
    step: int,
    model: OccupancyDenoiser,
    optimizer: torch.optim.Optimizer,
    lr_schedule: torch.optim.lr_scheduler.LRScheduler,
    rng: np.random.Generator,
    generator: torch.Generator,
    elapsed: float,
    hyper: dict[str, Any],
) -> None:
    """Write a complete checkpoint to a temporary directory, then move it into place."""
    final = root / f"step_{step:08d}"
    tmp = root / f".tmp_step_{step:08d}"
    shutil.rmtree(tmp, ignore_errors=True)
    save_checkpoint(tmp, model, model.config, {"step": step})
    opt_state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {"rng.torch": generator.get_state()}
    scalars: dict[str, dict[str, Any]] = {}
    for index, entries in opt_state["state"].items():
        for name, value in entries.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer.{index}.{name}"] = value.detach().contiguous().cpu()
            else:
                scalars.setdefault(str(index), {})[name] = value
    save_file(tensors, str(tmp / STATE_TENSORS))
    state = {
        "step": step,
        "elapsed_s": elapsed,
        "hyperparameters": hyper,
        "optimizer_param_groups": opt_state["param_groups"],
        "optimizer_scalars": scalars,
        "lr_schedule": lr_schedule.state_dict(),
        "numpy_rng": rng.bit_generator.state,
    }
    (tmp / STATE_JSON).write_text(json.dumps(state, indent=1))
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)


def _restore(
    path: Path,
    model: OccupancyDenoiser,
    optimizer: torch.optim.Optimizer,
    lr_schedule: torch.optim.lr_scheduler.LRScheduler,
    rng: np.random.Generator,
    generator: torch.Generator,
    config: PredictorConfig,
) -> tuple[int, float]:
    """Load a training checkpoint into the live objects; returns (step, elapsed seconds)."""
    saved_config, _ = read_config(path)
    if saved_config != config:
        raise CheckpointError(
            f"{path} was trained with config {saved_config.name!r} that differs from this run's "
            f"{config.name!r}; use another out_dir or resume=False"
        )
    load_state(model, read_tensors(path / WEIGHTS_FILE), path)
    tensors = read_tensors(path / STATE_TENSORS)
    try:
        state = json.loads((path / STATE_JSON).read_text())
        opt_state: dict[int, dict[str, Any]] = {}
        for key, value in tensors.items():
            if key.startswith("optimizer."):
                _, index, name = key.split(".", 2)
                opt_state.setdefault(int(index), {})[name] = value
        for index, entries in state["optimizer_scalars"].items():
            opt_state.setdefault(int(index), {}).update(entries)
        optimizer.load_state_dict(
            {"state": opt_state, "param_groups": state["optimizer_param_groups"]}
        )
        lr_schedule.load_state_dict(state["lr_schedule"])
        rng.bit_generator.state = state["numpy_rng"]
        generator.set_state(tensors["rng.torch"])
        return int(state["step"]), float(state["elapsed_s"])
    except (KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"{path} holds an unreadable training state: {exc}") from exc


def _prune(root: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` complete checkpoints."""
    done = complete_checkpoints(root)
    for old in done[: max(0, len(done) - max(keep, 1))]:
        shutil.rmtree(old, ignore_errors=True)
