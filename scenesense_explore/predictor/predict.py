"""The public ``Predictor``: local map (+ optional RGB-D points) in, K voted samples out."""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scenesense_explore.mapping import UNKNOWN, OccupancyMap
from scenesense_explore.predictor.calibration import METADATA_KEY, calibration_from_dict
from scenesense_explore.predictor.checkpoint import load_checkpoint
from scenesense_explore.predictor.config import (
    DEFAULT_STEPS,
    GRID_SHAPE,
    PRECISIONS,
    SAMPLERS,
    PredictorConfig,
)
from scenesense_explore.predictor.encoder import subsample_points
from scenesense_explore.predictor.frozen import FrozenDenoiser
from scenesense_explore.predictor.hardware import CpuFacts, cpu_facts
from scenesense_explore.predictor.model import (
    OccupancyDenoiser,
    build_model,
    count_parameters,
    from_model_layout,
    pick_device,
    to_model_layout,
)
from scenesense_explore.predictor.sampling import sample_occupancy

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights"
# How a denoiser runs: "frozen" TorchScript graphs (CPU only) or "eager" PyTorch modules.
EXECUTIONS: tuple[str, ...] = ("frozen", "eager")
# The path each number format takes on the CPU unless told otherwise
# (`benchmarks/predictor.py --compare-paths`, the shipped model's 4-window call on a 2-core
# AVX-512 BF16 host without AMX): bfloat16 frozen graphs (0.95 s; eager 0.98 s); float32
# eager, as its frozen graphs were slower (0.66 s against 0.73 s natively, 1.18 s against
# 1.20 s under the AVX2 restriction, where emulated bfloat16 took 6.2 s).
CPU_EXECUTION: dict[str, str] = {"bfloat16": "frozen", "float32": "eager"}

PointsInput = np.ndarray | Sequence[np.ndarray | None] | None


@dataclass
class Prediction:
    """K sampled completions of a local map and their per-voxel vote.

    ``vote``: float32 (40, 40, 23), the fraction of the K samples occupied at each voxel (the
    planner's occupancy probability); ``samples``: bool (K, 40, 40, 23). For a batch of N maps
    both gain a leading N axis. Observed voxels equal the observation in both.

    Predicted from a running map (``Predictor.predict_at``), it also knows where it lies:
    ``first_key`` (3,) is the map key of voxel (0, 0, 0), ``origin`` (3,) its corner in world
    metres, and ``observed`` the voxels the map had observed (both with the leading N axis in a
    batch).
    """

    vote: np.ndarray
    samples: np.ndarray
    first_key: np.ndarray | None = None
    origin: np.ndarray | None = None
    observed: np.ndarray | None = None

    @property
    def k(self) -> int:
        return int(self.samples.shape[-4])

    @property
    def agreement(self) -> np.ndarray:
        """How unanimous the samples are per voxel: 1 when all agree, 0 for an even split."""
        return np.abs(2.0 * self.vote - 1.0).astype(np.float32)


def crop_windows(occ_map: OccupancyMap, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) first keys and (N, 40, 40, 23) int8 crops of the map centred at ``centers``
    (N, 2 or 3; metres; the windows start at the floor slab, as the training crops do)."""
    centers = np.asarray(centers, dtype=float)
    if centers.ndim != 2 or centers.shape[1] not in (2, 3) or len(centers) == 0:
        raise ValueError(f"centers must be an (N, 2) or (N, 3) array, got {centers.shape}")
    if not np.isfinite(centers).all():
        raise ValueError("centers must be finite")
    keys = np.array([occ_map.crop_first_key(c[:2], GRID_SHAPE) for c in centers])
    maps = np.stack([occ_map.crop_keys(key, GRID_SHAPE) for key in keys])
    return keys, maps


def located(
    prediction: Prediction, first_keys: np.ndarray, maps: np.ndarray, voxel_size: float
) -> Prediction:
    """A batched prediction with its windows' first keys, origins and observed masks."""
    prediction.first_key = np.asarray(first_keys, np.int64)
    prediction.origin = prediction.first_key * float(voxel_size)
    prediction.observed = maps != UNKNOWN
    return prediction


def check_local_maps(local_map: np.ndarray) -> tuple[np.ndarray, bool]:
    """Validate one (40, 40, 23) or (N, 40, 40, 23) int8 map(s); returns (batch, single)."""
    if not isinstance(local_map, np.ndarray):
        raise ValueError(f"local_map must be a numpy array, not {type(local_map).__name__}")
    single = local_map.ndim == 3
    if local_map.shape[-3:] != GRID_SHAPE or local_map.ndim not in (3, 4):
        raise ValueError(
            f"local_map must have shape {GRID_SHAPE} or (N, *{GRID_SHAPE}), got {local_map.shape}"
        )
    if local_map.dtype != np.int8:
        raise ValueError(
            f"local_map must be int8 (-1 unknown, 0 free, 1 occupied), got {local_map.dtype}"
        )
    if local_map.size and (local_map.min() < -1 or local_map.max() > 1):
        bad = np.unique(local_map[(local_map < -1) | (local_map > 1)])[:5]
        raise ValueError(f"local_map values must be -1, 0 or 1; found {bad.tolist()}")
    batch = local_map[None] if single else local_map
    if len(batch) == 0:
        raise ValueError("local_map batch is empty")
    return batch, single


def check_points(points: np.ndarray, what: str = "rgbd") -> np.ndarray:
    """Validate a (P, 6) xyz+rgb cloud: finite numbers; returns it as float32."""
    if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] != 6:
        shape = getattr(points, "shape", None)
        raise ValueError(f"{what} must be a (P, 6) array of xyz (m) and rgb in [0, 1], got {shape}")
    if not np.issubdtype(points.dtype, np.number):
        raise ValueError(f"{what} must be numeric, got {points.dtype}")
    points = points.astype(np.float32, copy=False)
    if not np.isfinite(points).all():
        raise ValueError(f"{what} contains NaN or infinite values")
    return points


def choose_precision(
    configured: str,
    device: torch.device,
    hardware: CpuFacts | None = None,
    requested: str | None = None,
) -> str:
    """The number format a predictor runs by default: ``requested`` when given; else the
    config's, except that bfloat16 becomes float32 on a CPU that does not compute it natively
    (``hardware.bfloat16_native``: emulated bfloat16 is slower than float32 there). A float32
    config stays float32 everywhere: its calibration was fitted on float32 votes."""
    chosen = requested or configured
    if chosen not in PRECISIONS:
        raise ValueError(f"unknown precision {chosen!r}; choose from {PRECISIONS}")
    emulated = device.type == "cpu" and not (hardware or cpu_facts()).bfloat16_native
    if requested is None and chosen == "bfloat16" and emulated:
        return "float32"
    return chosen


class Predictor:
    """A loaded denoiser that completes local occupancy maps by inpainting."""

    def __init__(
        self,
        model: OccupancyDenoiser,
        metadata: dict[str, Any] | None = None,
        device: str | torch.device | None = None,
        precision: str | None = None,
        execution: str | None = None,
    ) -> None:
        """``precision``: the number format of calls that name none (default: the config's,
        lowered to float32 on a CPU where bfloat16 is not native, see :func:`choose_precision`);
        ``execution``: "frozen" or "eager" (default: :data:`CPU_EXECUTION` on the CPU, eager
        elsewhere). A ``precision`` passed to a call still wins over both defaults."""
        self.device = pick_device(device)
        self.model = model.to(self.device).eval()
        if self.device.type == "cpu":
            # oneDNN convolutions prefer NHWC (measured: a few per cent per lean prediction).
            self.model.to(memory_format=torch.channels_last)
        self.config: PredictorConfig = model.config
        if execution is not None and execution not in EXECUTIONS:
            raise ValueError(f"unknown execution {execution!r}; choose from {EXECUTIONS}")
        if execution == "frozen" and self.device.type != "cpu":
            raise ValueError("frozen graphs run on the CPU only")
        self._execution = execution
        # the CPU's facts (None off the CPU), read once: they decide the default number format
        self.hardware: CpuFacts | None = cpu_facts() if self.device.type == "cpu" else None
        self.precision = choose_precision(
            self.config.precision, self.device, self.hardware, requested=precision
        )
        # the denoiser by number format: float32 is ``model`` itself unless it runs frozen;
        # bfloat16 is a cast (and on the CPU by default frozen) copy made on first use
        self._denoisers: dict[str, OccupancyDenoiser | FrozenDenoiser] = {}
        self.metadata = metadata or {}
        table = self.metadata.get(METADATA_KEY)
        # the vote -> probability table fitted on validation (`calibrate`), if the model has one
        self.calibration = None if table is None else calibration_from_dict(table)

    def execution_of(self, precision: str | None = None) -> str:
        """How a number format runs here: "frozen" or "eager"."""
        precision = self._precision(precision)
        if self.device.type != "cpu":
            return "eager"
        return self._execution or CPU_EXECUTION[precision]

    @property
    def execution(self) -> str:
        """What a call that names no number format runs, in a few words, for benchmarks and
        logs: e.g. "bfloat16 frozen graphs (AVX-512 BF16)", "float32 eager (AVX2; bfloat16
        not native)", "float32 eager (cuda)"."""
        how = {"frozen": "frozen graphs", "eager": "eager"}[self.execution_of()]
        if self.hardware is None:
            return f"{self.precision} {how} ({self.device.type})"
        isa = self.hardware.bfloat16_isa
        if self.precision == "bfloat16":
            why = isa or f"{self.hardware.vector_isa}; bfloat16 emulated, as asked"
        elif isa is None:
            why = f"{self.hardware.vector_isa}; bfloat16 not native"
        else:
            why = f"{self.hardware.vector_isa}; {isa} unused"
        return f"{self.precision} {how} ({why})"

    @classmethod
    def load(
        cls,
        path: str | Path | None = None,
        device: str | torch.device | None = None,
        precision: str | None = None,
        execution: str | None = None,
    ) -> Predictor:
        """Load a checkpoint directory; ``None`` means the default shipped in the package.
        ``precision`` and ``execution`` as for the constructor."""
        if path is None:
            if not (DEFAULT_WEIGHTS / "config.json").is_file():
                raise FileNotFoundError(
                    f"no default predictor checkpoint at {DEFAULT_WEIGHTS} yet: train one with "
                    "scenesense_explore.predictor.train(data_dir, 'lean', out_dir, ...) "
                    "(`scenesense-explore train --preset lean`) and copy out_dir/model/ there, "
                    "or pass the path of a checkpoint directory"
                )
            path = DEFAULT_WEIGHTS
        model, _, metadata = load_checkpoint(path)
        return cls(model, metadata, device, precision=precision, execution=execution)

    @classmethod
    def from_config(
        cls,
        config: PredictorConfig,
        seed: int = 0,
        device: str | torch.device | None = None,
        precision: str | None = None,
        execution: str | None = None,
    ) -> Predictor:
        """An untrained predictor with seeded random weights (for timing and tests)."""
        model = build_model(config, seed=seed)
        return cls(model, {"untrained": True}, device, precision=precision, execution=execution)

    def probability(self, vote: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """Occupancy probability of the voxels of a vote: the unobserved ones through the
        calibration when the model has one; the ``observed`` ones keep their 0 or 1."""
        if self.calibration is None:
            return vote
        return self.calibration.apply(vote, observed)

    def require_calibration(self) -> None:
        """Refuse a model without a calibration where scores are meant to be on the planner's
        probabilities (a raw vote would silently pass for one)."""
        if self.calibration is None:
            raise ValueError("calibrated scores need a checkpoint with a calibration (`calibrate`)")

    def calibrated_probability(self, vote: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """:meth:`probability` after :meth:`require_calibration`."""
        self.require_calibration()
        return self.calibration.apply(vote, observed)

    def _precision(self, precision: str | None) -> str:
        precision = precision or self.precision
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; choose from {PRECISIONS}")
        return precision

    def denoiser(self, precision: str | None = None) -> OccupancyDenoiser | FrozenDenoiser:
        """The denoiser in a number format (default: :attr:`precision`). bfloat16 is a copy
        whose weights are cast once, which skips autocast's cast of every weight at every step.
        On the CPU a format runs frozen graphs (:class:`FrozenDenoiser`) where
        :meth:`execution_of` says so (bfloat16 by default; both measured in
        ``benchmarks/predictor.py``). Copies are made from ``model`` on first use, so change the
        weights before predicting, not after. Eager float32 is ``model`` itself."""
        precision = self._precision(precision)
        if precision not in self._denoisers:
            base = self.model
            if precision == "bfloat16":
                base = copy.deepcopy(self.model).to(torch.bfloat16)
            if self.execution_of(precision) == "frozen":
                self._denoisers[precision] = FrozenDenoiser(base)
            else:
                self._denoisers[precision] = base
        return self._denoisers[precision]

    @property
    def conditional(self) -> bool:
        """Whether :meth:`predict` can use an RGB-D point cloud."""
        return self.config.conditional

    @property
    def num_parameters(self) -> int:
        """Trainable parameters of the denoiser (and encoder)."""
        return count_parameters(self.model)

    def sampling_settings(
        self, sampler: str | None = None, steps: int | None = None, guidance: float | None = None
    ) -> tuple[str, int, float]:
        """The (sampler, steps, guidance) a prediction will use, defaults filled in and checked."""
        sampler = sampler or self.config.sampler
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; choose from {SAMPLERS}")
        if steps is None:
            steps = self.config.steps if sampler == self.config.sampler else DEFAULT_STEPS[sampler]
        max_steps = self.config.schedule.num_train_timesteps
        if (
            isinstance(steps, bool)
            or not isinstance(steps, (int, np.integer))
            or not 1 <= steps <= max_steps
        ):
            raise ValueError(f"steps must be an integer in [1, {max_steps}], got {steps!r}")
        guidance = self.config.guidance if guidance is None else float(guidance)
        if not math.isfinite(guidance) or guidance < 0:
            raise ValueError(f"guidance must be a finite number >= 0, got {guidance}")
        return sampler, int(steps), guidance

    def predict(
        self,
        local_map: np.ndarray,
        rgbd: PointsInput = None,
        k: int | None = None,
        steps: int | None = None,
        guidance: float | None = None,
        sampler: str | None = None,
        seed: int | None = None,
        inpaint: bool = True,
        precision: str | None = None,
    ) -> Prediction:
        """Draw ``k`` completions of ``local_map`` in one batch and vote them (default: the
        checkpoint's ``samples``).

        ``local_map``: int8 (40, 40, 23) or (N, 40, 40, 23), -1 unknown / 0 free / 1 occupied.
        ``rgbd``: a (P, 6) crop-frame cloud (xyz metres, rgb in [0, 1]) for one map; for a batch,
        an (N, P, 6) array or a list of N clouds (``None`` or empty rows: no conditioning).
        ``steps``/``guidance``/``sampler`` default to the checkpoint's config. ``seed`` makes the
        result deterministic. ``inpaint=False`` exists only for the paper's ablation.
        ``precision``: the denoiser's number format (default: :attr:`precision`, the config's
        unless this CPU lacks native bfloat16; see PRECISIONS).
        """
        maps, single = check_local_maps(local_map)
        k = self.config.samples if k is None else k
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        sampler, steps, guidance = self.sampling_settings(sampler, steps, guidance)
        clouds = self._clouds(rgbd, len(maps), single)

        generator = torch.Generator(self.device)
        if seed is None:
            generator.seed()
        else:
            generator.manual_seed(int(seed))
        observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(maps))).to(self.device)
        observed = observed.repeat_interleave(k, dim=0)
        tokens = None
        if clouds is not None and guidance > 0 and any(c is not None and len(c) for c in clouds):
            tokens = self._encode(clouds, seed, generator).repeat_interleave(k, dim=0)
        precision = self._precision(precision)
        x = sample_occupancy(
            self.denoiser(precision),
            observed,
            precision=precision,
            sampler=sampler,
            steps=steps,
            generator=generator,
            tokens=tokens,
            guidance=guidance,
            inpaint=inpaint,
        )
        samples = from_model_layout((x > 0).cpu().numpy()).reshape(len(maps), k, *GRID_SHAPE)
        vote = samples.mean(axis=1, dtype=np.float32)
        if single:
            return Prediction(vote=vote[0], samples=samples[0])
        return Prediction(vote=vote, samples=samples)

    def warm_up(
        self, windows: Sequence[int] = (1,), k: int | None = None, steps: int | None = None
    ) -> None:
        """Predict ``n`` all-unknown windows once for each ``n`` in ``windows`` (with ``k``
        and ``steps`` as the calls to come will use them), so that what a batch shape builds on
        first use (a frozen graph, about 2 s on the CPU; oneDNN's kernels otherwise) is built
        before the first call that is timed."""
        for n in windows:
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                raise ValueError(f"window counts must be integers >= 1, got {n!r}")
            self.predict(np.full((int(n), *GRID_SHAPE), UNKNOWN, np.int8), k=k, steps=steps, seed=0)

    def predict_at(
        self,
        occ_map: OccupancyMap,
        centers: np.ndarray,
        k: int | None = None,
        seed: int | None = None,
        **sampling: Any,
    ) -> Prediction:
        """Predict (N, 40, 40, 23) windows of a running map centred at world points ``centers``
        (N, 2 or 3; metres) in one batch of N x k samples, with each window's place in the
        world. ``sampling``: ``steps``, ``guidance``, ``sampler`` as for ``predict``."""
        first_keys, maps = crop_windows(occ_map, centers)
        out = self.predict(maps, k=k, seed=seed, **sampling)
        if out.vote.ndim == 3:
            out = Prediction(out.vote[None], out.samples[None])
        return located(out, first_keys, maps, occ_map.voxel_size)

    def _clouds(self, rgbd: PointsInput, n: int, single: bool) -> list[np.ndarray | None] | None:
        """Validated per-map clouds, or None when there is nothing to condition on."""
        if rgbd is None:
            return None
        if not self.conditional:
            raise ValueError(
                f"this predictor ({self.config.name}) is unconditional: pass rgbd=None "
                "(check Predictor.conditional)"
            )
        if not single and isinstance(rgbd, np.ndarray) and rgbd.ndim != 3:
            raise ValueError(f"rgbd for a batch of {n} maps must be (N, P, 6), got {rgbd.shape}")
        clouds = [rgbd] if single else list(rgbd)
        if len(clouds) != n:
            raise ValueError(f"got {len(clouds)} point clouds for {n} local maps")
        return [None if c is None else check_points(c, "rgbd") for c in clouds]

    def _encode(
        self, clouds: list[np.ndarray | None], seed: int | None, generator: torch.Generator
    ) -> torch.Tensor:
        """Tokens for each cloud; missing or empty clouds get the null token. Not called when
        the tokens would go unused (guidance 0, or no cloud at all)."""
        enc = self.config.encoder
        assert enc is not None
        rng = np.random.default_rng(seed)
        filled = [c is not None and len(c) > 0 for c in clouds]
        rows = [
            subsample_points(c, enc.num_points, rng)
            if ok
            else np.zeros((enc.num_points, 6), np.float32)
            for c, ok in zip(clouds, filled, strict=True)
        ]
        points = torch.from_numpy(np.stack(rows)).to(self.device)
        has = torch.tensor(filled, device=self.device)
        with torch.inference_mode():
            return self.model.encode(points, has, generator)
