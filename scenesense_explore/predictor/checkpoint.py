"""Checkpoints as JSON + safetensors only: loading never unpickles anything.

A checkpoint directory holds ``config.json`` (format tag, the PredictorConfig, free metadata) and
``model.safetensors`` (the state dict).
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from scenesense_explore.predictor.calibration import METADATA_KEY
from scenesense_explore.predictor.config import PredictorConfig
from scenesense_explore.predictor.model import OccupancyDenoiser

FORMAT = "scenesense-explore-predictor"
FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, or not matching its config."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """A checkpoint file or directory that does not exist."""


def save_checkpoint(
    directory: str | Path,
    model: OccupancyDenoiser,
    config: PredictorConfig | None = None,
    extra_metadata: dict[str, Any] | None = None,
) -> Path:
    """Write ``model`` (and its config, default ``model.config``) to ``directory``; return it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    config = config or model.config
    header = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": config.to_dict(),
        "metadata": extra_metadata or {},
    }
    text = json.dumps(header, indent=2)  # fails before touching the weights if not JSON-ready
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    save_file(state, str(directory / WEIGHTS_FILE), metadata={"format": FORMAT})
    (directory / CONFIG_FILE).write_text(text)
    return directory


def fingerprint(directory: str | Path) -> str:
    """A short hash of what a checkpoint predicts with: its weights, its model and sampler
    config and its vote calibration (which lives in the config's metadata). Results made
    with other weights or another calibration carry another fingerprint; descriptive
    metadata (how and from what it was trained) does not change it."""
    paths = [Path(directory).resolve() / name for name in (CONFIG_FILE, WEIGHTS_FILE)]
    for path in paths:
        if not path.is_file():
            raise CheckpointNotFoundError(f"{path} does not exist")
    stamps = tuple((str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in paths)
    return _hash_checkpoint(stamps)


@functools.lru_cache(maxsize=16)
def _hash_checkpoint(stamps: tuple[tuple[str, int, int], ...]) -> str:
    """sha256 of the predicting part of the config and the weights, cached while their
    paths, times and sizes stay the same."""
    (config_path, *_), (weights_path, *_) = stamps
    header = json.loads(Path(config_path).read_text())
    predicting = {k: v for k, v in header.items() if k != "metadata"}
    predicting[METADATA_KEY] = header.get("metadata", {}).get(METADATA_KEY)
    digest = hashlib.sha256(json.dumps(predicting, sort_keys=True).encode())
    digest.update(Path(weights_path).read_bytes())
    return digest.hexdigest()[:16]


def read_config(directory: str | Path) -> tuple[PredictorConfig, dict[str, Any]]:
    """The config and metadata of a checkpoint directory, without touching its weights."""
    path = Path(directory) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointNotFoundError(f"checkpoint config not found: {path}")
    try:
        header = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a {FORMAT} checkpoint config")
    if header.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has format version {header.get('format_version')}; "
            f"this code reads version {FORMAT_VERSION}"
        )
    try:
        config = PredictorConfig.from_dict(header["config"])
    except (KeyError, ValueError) as exc:
        raise CheckpointError(f"{path} holds an invalid config: {exc}") from exc
    return config, header.get("metadata", {})


# The config fields that say how to sample, not what the weights are: the settings chosen on
# validation after training may change them.
INFERENCE_FIELDS: tuple[str, ...] = ("sampler", "steps", "guidance", "precision", "samples")


def update_metadata(directory: str | Path, **items: Any) -> Path:
    """Merge ``items`` into a checkpoint's metadata (its weights are not touched)."""
    read_config(directory)  # a clear error for anything but a checkpoint
    return _rewrite(directory, lambda header: header["metadata"].update(items))


def set_inference_defaults(directory: str | Path, **changes: Any) -> PredictorConfig:
    """Change a checkpoint's sampling defaults (``INFERENCE_FIELDS`` only: the weights'
    architecture stays what it was trained as); returns the new, validated config."""
    config, _ = read_config(directory)
    other = sorted(set(changes) - set(INFERENCE_FIELDS))
    if other:
        raise ValueError(f"only {INFERENCE_FIELDS} can change after training, not {other}")
    new = replace(config, **changes).validate()
    _rewrite(directory, lambda header: header.update(config=new.to_dict()))
    return new


def _rewrite(directory: str | Path, change: Callable[[dict[str, Any]], None]) -> Path:
    """Apply ``change`` to a checkpoint's config.json header and replace the file atomically."""
    path = Path(directory) / CONFIG_FILE
    header = json.loads(path.read_text())
    header.setdefault("metadata", {})
    change(header)
    text = json.dumps(header, indent=2)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def read_tensors(path: str | Path) -> dict[str, torch.Tensor]:
    """All tensors of a safetensors file, as CPU tensors; CheckpointError if missing or corrupt."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointNotFoundError(f"checkpoint weights not found: {path}")
    try:
        return load_file(str(path), device="cpu")
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path} is not a readable safetensors file: {exc}") from exc


def load_state(model: torch.nn.Module, state: dict[str, torch.Tensor], source: str | Path) -> None:
    """Copy ``state`` into ``model``, naming missing, unexpected and mis-shaped tensors."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = [
        f"{k}: file {tuple(state[k].shape)} vs config {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and state[k].shape != v.shape
    ]
    if missing or unexpected or wrong:
        problems = [f"{len(missing)} missing (e.g. {missing[:3]})"] if missing else []
        problems += [f"{len(unexpected)} unexpected (e.g. {unexpected[:3]})"] if unexpected else []
        problems += [f"{len(wrong)} of the wrong shape (e.g. {wrong[:3]})"] if wrong else []
        raise CheckpointError(f"{source} does not match its config: tensors " + "; ".join(problems))
    model.load_state_dict(state)


def load_checkpoint(
    directory: str | Path, device: str | torch.device = "cpu"
) -> tuple[OccupancyDenoiser, PredictorConfig, dict[str, Any]]:
    """Rebuild a checkpoint's model and load its weights; returns (model, config, metadata)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise CheckpointNotFoundError(f"checkpoint directory not found: {directory}")
    config, metadata = read_config(directory)
    state = read_tensors(directory / WEIGHTS_FILE)
    model = OccupancyDenoiser(config)
    load_state(model, state, directory / WEIGHTS_FILE)
    return model.to(device).eval(), config, metadata
