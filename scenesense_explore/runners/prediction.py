"""Filling the predicted layer during an episode: where to predict, with what, and when the
result may be used.

A *source* completes windows of the running map: ``scenesense`` (the diffusion predictor, K
samples voted), ``oracle`` (the house's ground truth, an upper bound on what any predictor
could give) or ``heuristic`` (a rule a student could write: the floor continues, walls
continue upward and along their line). The ``PredictionWorker`` runs a source asynchronously
in simulated time: a prediction requested at t becomes usable at t + its latency while the
robot keeps following its path, and is then fused into the ``PredictedLayer``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from scenesense_explore.houses.groundtruth import GroundTruth
from scenesense_explore.mapping import UNKNOWN, OccupancyMap, PredictedLayer
from scenesense_explore.mapping.completion import heuristic
from scenesense_explore.runners.latency import LatencyModel

if TYPE_CHECKING:
    from scenesense_explore.predictor import Predictor

SOURCES = ("scenesense", "oracle", "oracle-map", "heuristic")
GROUND_TRUTH_SOURCES = ("oracle", "oracle-map")  # built anew for each house
WINDOW_SHAPE = (40, 40, 23)  # the predictor's window: 4 x 4 x 2.3 m at 0.1 m


@dataclass(frozen=True)
class PredictionConfig:
    """What the worker predicts and how often. Seconds, metres.

    ``windows``: one window centred at the robot plus ``windows - 1`` at the best candidate
    frontiers of the last plan. ``latency``: how prediction compute becomes simulated time
    (None: the episode's planning latency model, with ``fixed_s`` from ``fixed_latency_s``).
    A window is predicted again only once at least ``min_new_voxels`` of it were observed
    since its last prediction.
    """

    source: str = "scenesense"
    k: int | None = None  # samples voted per window (None: the checkpoint's)
    windows: int = 3
    period_s: float = 1.0
    fixed_latency_s: float = 0.3
    latency: LatencyModel | None = None
    newest_weight: float = 0.5
    min_new_voxels: int = 200
    steps: int | None = None  # diffusion steps (None: the checkpoint's)
    checkpoint: str | None = None  # a checkpoint directory (None: the shipped weights)
    calibrated: bool = True  # read votes through the checkpoint's calibration, if it has one

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"prediction source must be one of {SOURCES}, got {self.source!r}")
        if (self.k is not None and self.k < 1) or self.windows < 1:
            raise ValueError("k and windows must be >= 1")
        if self.period_s <= 0:
            raise ValueError("period_s must be > 0 seconds")
        if self.fixed_latency_s < 0:
            raise ValueError("fixed_latency_s must be >= 0 seconds")

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any]) -> PredictionConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(settings) - names
        if unknown:
            raise ValueError(
                f"unknown prediction settings {sorted(unknown)}; valid: {sorted(names)}"
            )
        settings = dict(settings)
        if isinstance(settings.get("latency"), Mapping):
            settings["latency"] = LatencyModel(**settings["latency"])
        return cls(**settings)


@dataclass
class WindowVotes:
    """Predicted occupancy of N windows of the map: ``vote`` (N, nx, ny, nz) in [0, 1] (40 x
    40 x 23 windows, but for ``oracle-map``'s one window over the whole house),
    ``agreement`` of the same shape (1: the samples agreed), ``first_key`` (N, 3)."""

    vote: np.ndarray
    agreement: np.ndarray
    first_key: np.ndarray


class PredictionSource(Protocol):
    def predict_windows(
        self, occ_map: OccupancyMap, centers: np.ndarray, seed: int
    ) -> WindowVotes: ...


def window_keys(occ_map: OccupancyMap, centers: np.ndarray) -> np.ndarray:
    """(N, 3) first keys of the windows centred at ``centers`` (N, 2+; metres)."""
    return np.array([occ_map.crop_first_key(c[:2], WINDOW_SHAPE) for c in centers], np.int64)


@functools.lru_cache(maxsize=2)
def _loaded_predictor(checkpoint: str | None, version: str) -> Predictor:
    from scenesense_explore.predictor import Predictor

    return Predictor.load(checkpoint)


@functools.lru_cache(maxsize=8)
def _warmed_predictor(
    checkpoint: str | None, version: str, windows: int, k: int | None, steps: int | None
) -> Predictor:
    predictor = _loaded_predictor(checkpoint, version)
    predictor.warm_up(range(1, windows + 1), k=k, steps=steps)
    return predictor


def shared_predictor(
    checkpoint: str | None, windows: int = 1, k: int | None = None, steps: int | None = None
) -> Predictor:
    """The process's predictor of ``checkpoint`` (None: the shipped one), loaded once per
    version of its files (whatever the calls) and warmed up once for calls of 1 to ``windows``
    windows of ``k`` samples and ``steps``: the episodes of a sweep worker neither reload it
    nor pay for building its frozen graphs inside a measured latency. Predictions depend only
    on their inputs and seed, so sharing it changes none."""
    return _warmed_predictor(checkpoint, predictor_version(checkpoint), windows, k, steps)


def predictor_version(checkpoint: str | None) -> str:
    """The fingerprint of a checkpoint directory (None: the shipped one)."""
    from scenesense_explore.predictor import DEFAULT_WEIGHTS
    from scenesense_explore.predictor.checkpoint import fingerprint

    return fingerprint(checkpoint or DEFAULT_WEIGHTS)


class DiffusionSource:
    """The SceneSense-style diffusion predictor, K samples per window in one batch, for calls
    of up to ``windows`` windows."""

    def __init__(
        self,
        k: int | None = None,
        steps: int | None = None,
        checkpoint: str | None = None,
        calibrated: bool = True,
        windows: int = 1,
    ):
        self.predictor = shared_predictor(checkpoint, windows, k, steps)
        self.k, self.steps, self.calibrated = k, steps, calibrated

    def predict_windows(self, occ_map: OccupancyMap, centers: np.ndarray, seed: int) -> WindowVotes:
        out = self.predictor.predict_at(occ_map, centers, k=self.k, seed=seed, steps=self.steps)
        vote = self.predictor.probability(out.vote, out.observed) if self.calibrated else out.vote
        return WindowVotes(vote, out.agreement, out.first_key)


class OracleSource:
    """The ground truth as the prediction: what a perfect predictor would say."""

    def __init__(self, ground_truth: GroundTruth) -> None:
        self.ground_truth = ground_truth

    def predict_windows(self, occ_map: OccupancyMap, centers: np.ndarray, seed: int) -> WindowVotes:
        keys = window_keys(occ_map, centers)
        vote = np.stack([self.ground_truth.crop_keys(k, WINDOW_SHAPE) for k in keys])
        vote = vote.astype(np.float32)
        return WindowVotes(vote, np.ones_like(vote), keys)


class OracleMapSource:
    """The whole house's ground truth as the prediction, all at once (the first request
    returns it as one window; later ones return nothing): the bound on what any prediction
    of unknown space could give this planner, windows and cadence aside."""

    def __init__(self, ground_truth: GroundTruth) -> None:
        self.ground_truth = ground_truth
        self.sent = False

    def predict_windows(self, occ_map: OccupancyMap, centers: np.ndarray, seed: int) -> WindowVotes:
        if self.sent:
            empty = np.zeros((0, *WINDOW_SHAPE), np.float32)
            return WindowVotes(empty, empty, np.zeros((0, 3), np.int64))
        self.sent = True
        gt = self.ground_truth
        vote = gt.occupancy.astype(np.float32)[None]
        first_key = np.round(gt.origin / gt.voxel_size).astype(np.int64)[None]
        return WindowVotes(vote, np.ones_like(vote), first_key)


class HeuristicSource:
    """A trivial predictor: unknown floor-slab voxels are floor; above an observed obstacle
    voxel the column stays occupied (walls continue upward); a straight run of at least
    ``min_run`` occupied columns continues through mostly unknown columns for up to ``reach``
    columns (walls continue along their line); everything else unknown is free."""

    def __init__(self, min_run: int = 3, reach: int = 10) -> None:
        self.min_run, self.reach = min_run, reach

    def predict_windows(self, occ_map: OccupancyMap, centers: np.ndarray, seed: int) -> WindowVotes:
        keys = window_keys(occ_map, centers)
        vote = np.stack([self.complete(occ_map.crop_keys(k, WINDOW_SHAPE)) for k in keys])
        return WindowVotes(vote, np.ones_like(vote), keys)

    def complete(self, window: np.ndarray) -> np.ndarray:
        """Probability (0 or 1) of one (nx, ny, nz) window whose layer 0 is the floor slab."""
        return heuristic(window, self.reach, self.min_run).astype(np.float32)


def predictor_fingerprint(config: PredictionConfig | None) -> str | None:
    """The fingerprint of the checkpoint that ``config`` predicts with (None: no diffusion
    model), so that results made with other weights can be told apart."""
    if config is None or config.source != "scenesense":
        return None
    return predictor_version(config.checkpoint)


def make_source(config: PredictionConfig, ground_truth: GroundTruth) -> PredictionSource:
    if config.source == "oracle":
        return OracleSource(ground_truth)
    if config.source == "oracle-map":
        return OracleMapSource(ground_truth)
    if config.source == "heuristic":
        return HeuristicSource()
    return DiffusionSource(
        config.k, config.steps, config.checkpoint, config.calibrated, config.windows
    )


@dataclass
class _InFlight:
    votes: WindowVotes
    ready_s: float


@dataclass
class PredictionStats:
    requests: int = 0
    windows: int = 0
    compute_ms: list[float] = field(default_factory=list)
    fused_voxels: int = 0

    def summary(self) -> dict:
        ms = np.array(self.compute_ms)
        return {
            "predictions": self.requests,
            "predicted_windows": self.windows,
            "prediction_ms_median": float(np.median(ms)) if len(ms) else None,
            "prediction_ms_p90": float(np.percentile(ms, 90)) if len(ms) else None,
            "predicted_voxels_fused": self.fused_voxels,
        }


class PredictionWorker:
    """Runs a source every ``period_s`` of simulated time, one request in flight at a time,
    and fuses each result into ``layer`` once its latency has passed."""

    def __init__(
        self,
        source: PredictionSource,
        config: PredictionConfig,
        layer: PredictedLayer,
        latency: LatencyModel,
        seed: int = 0,
    ) -> None:
        self.source, self.config, self.layer, self.latency = source, config, layer, latency
        self.seed = seed
        self.stats = PredictionStats()
        self.in_flight: _InFlight | None = None
        self.next_due_s = 0.0
        self._seen: dict[tuple[int, int], int] = {}  # window key -> observed voxels then

    @property
    def busy(self) -> bool:
        return self.in_flight is not None

    def step(self, occ_map: OccupancyMap, now: float, centers: Sequence[np.ndarray]) -> None:
        """Fuse a result that became usable; request a new prediction when one is due."""
        if self.in_flight is not None and now >= self.in_flight.ready_s - 1e-9:
            votes, self.in_flight = self.in_flight.votes, None
            for vote, agree, key in zip(votes.vote, votes.agreement, votes.first_key, strict=True):
                self.stats.fused_voxels += self.layer.fuse(vote, key, occ_map, agree)
        if self.in_flight is None and now >= self.next_due_s - 1e-9:
            self.next_due_s = now + self.config.period_s
            self._request(occ_map, now, centers)

    def _request(self, occ_map: OccupancyMap, now: float, centers: Sequence[np.ndarray]) -> None:
        chosen = self._changed(occ_map, np.array([c[:2] for c in centers], float))
        if not len(chosen):
            return
        t0 = time.perf_counter()
        votes = self.source.predict_windows(occ_map, chosen, self.seed + self.stats.requests)
        compute = time.perf_counter() - t0
        self.stats.requests += 1
        self.stats.windows += len(chosen)
        self.stats.compute_ms.append(compute * 1e3)
        self.in_flight = _InFlight(votes, now + self.latency.charge(compute))

    def _changed(self, occ_map: OccupancyMap, centers: np.ndarray) -> np.ndarray:
        """The windows (at most ``windows``) whose map changed enough since they were last
        predicted; a window is known by its first key's column."""
        keep = []
        for center, key in zip(centers, window_keys(occ_map, centers), strict=True):
            if len(keep) >= self.config.windows:
                break
            tag = (int(key[0]) // 5, int(key[1]) // 5)
            observed = int((occ_map.crop_keys(key, WINDOW_SHAPE) != UNKNOWN).sum())
            if observed - self._seen.get(tag, -(10**9)) >= self.config.min_new_voxels:
                self._seen[tag] = observed
                keep.append(center)
        return np.array(keep, float).reshape(-1, 2)
