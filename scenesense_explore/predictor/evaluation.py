"""Model-versus-running-map evaluation on a split's shards (what ``predict-eval`` reports)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from scenesense_explore.mapping import UNKNOWN
from scenesense_explore.predictor.calibration import (
    CALIBRATIONS,
    METADATA_KEY,
    Calibration,
    DistanceCalibration,
    VoteCalibration,
)
from scenesense_explore.predictor.checkpoint import load_checkpoint, update_metadata
from scenesense_explore.predictor.context import ContextCalibration
from scenesense_explore.predictor.data import read_shard, shard_paths
from scenesense_explore.predictor.metrics_eval import (
    fid_kid,
    fid_kid_status,
    mmd,
    vp_over_vo,
)
from scenesense_explore.predictor.predict import Predictor
from scenesense_explore.predictor.scores import all_scores, calibration, trivial_scores


@dataclass
class EvalData:
    """Local maps, ground truth and (optionally) point clouds of a split, in shard order."""

    local_map: np.ndarray  # (N, 40, 40, 23) int8
    gt: np.ndarray  # (N, 40, 40, 23) bool
    points: list[np.ndarray] | None  # N clouds (P, 6), when every shard has them


def load_eval_data(data_dir: str | Path, max_samples: int | None = None) -> EvalData:
    """Read the shards of ``data_dir`` (or the one shard it names) in order, stopping after
    ``max_samples`` frames."""
    maps, gts, clouds = [], [], []
    have_points, total = True, 0
    for path in shard_paths(data_dir):
        arrays = read_shard(path)
        n = len(arrays["gt"])
        take = n if max_samples is None else min(n, max_samples - total)
        maps.append(arrays["local_map"][:take])
        gts.append(arrays["gt"][:take])
        have_points = have_points and "points" in arrays
        if have_points:
            clouds.extend(arrays["points"][:take].astype(np.float32))
        total += take
        if max_samples is not None and total >= max_samples:
            break
    return EvalData(np.concatenate(maps), np.concatenate(gts), clouds if have_points else None)


def _summary(pred: np.ndarray, data: EvalData, with_fid: bool) -> tuple[dict[str, Any], list]:
    scores: dict[str, Any] = all_scores(pred, data.gt, data.local_map)
    scores["mmd"] = mmd(pred, data.gt) if len(pred) >= 2 else None
    ratios = vp_over_vo(pred, data.local_map)
    finite = ratios[np.isfinite(ratios)]
    scores["vp_over_vo_mean"] = float(finite.mean()) if len(finite) else None
    if with_fid:
        result = fid_kid(pred, data.gt)
        scores["fid"], scores["kid_x1000"] = result.get("fid"), result.get("kid_x1000")
    series = [None if not np.isfinite(r) else round(float(r), 4) for r in ratios]
    return scores, series


def evaluate_predictor(
    predictor: Predictor,
    data: str | Path | EvalData,
    *,
    threshold: float = 0.5,
    calibrated: bool = False,
    max_samples: int | None = None,
    with_fid: bool = True,
    progress: bool = True,
    **sampling: Any,
) -> dict[str, Any]:
    """Score the model's voted prediction (vote >= ``threshold``, or with ``calibrated`` the
    probability of the checkpoint's calibration >= ``threshold``, as the planner reads it), the
    running map and the trivial rules; ``sampling`` are ``predict_votes``' keywords (k, steps,
    sampler, guidance, use_rgbd, inpaint, seed, batch_size).

    The running map's prediction is its observed-occupied voxels. Returns a JSON-ready dict with
    ``model`` and ``running_map`` score blocks (f1, iou, precision, recall, their ``_unobserved``
    versions, band and column error rates, ``mmd``, ``vp_over_vo_mean``, ``fid`` and
    ``kid_x1000`` or None), ``trivial`` (every rule's scores), the vote's ``calibration``, the
    per-frame v_p / v_o series, the FID/KID availability note and the settings used.
    """
    sampler, steps, guidance = predictor.sampling_settings(
        sampling.pop("sampler", None), sampling.pop("steps", None), sampling.pop("guidance", None)
    )
    if calibrated:  # before the prediction, not after it
        predictor.require_calibration()
    if sampling.get("k") is None:
        sampling["k"] = predictor.config.samples
    k, seed = sampling["k"], sampling.setdefault("seed", 0)
    use_rgbd, inpaint = sampling.get("use_rgbd", True), sampling.get("inpaint", True)
    if not isinstance(data, EvalData):
        data = load_eval_data(data, max_samples)
    use_clouds = use_rgbd and predictor.conditional
    t0 = time.perf_counter()
    votes = predict_votes(
        predictor,
        data,
        steps=steps,
        sampler=sampler,
        guidance=guidance,
        progress=progress,
        **sampling,
    )
    n = len(data.gt)
    seconds = (time.perf_counter() - t0) / n
    observed = data.local_map != UNKNOWN
    score = predictor.calibrated_probability(votes, observed) if calibrated else votes
    predicted = score >= threshold
    clouds = data.points if use_clouds else None
    running = data.local_map == 1
    model_scores, model_series = _summary(predicted, data, with_fid)
    map_scores, map_series = _summary(running, data, with_fid)
    note = fid_kid_status() if with_fid else {"available": False, "reason": "with_fid=False"}
    return {
        "n_frames": n,
        "settings": {
            "k": k,
            "sampler": sampler,
            "steps": steps,
            "guidance": guidance,
            "rgbd": clouds is not None,
            "inpaint": inpaint,
            "threshold": threshold,
            "calibrated": calibrated,
            "seed": seed,
            "preset": predictor.config.name,
        },
        "model": model_scores,
        "running_map": map_scores,
        "trivial": trivial_scores(data.gt, data.local_map),
        "calibration": calibration(votes, data.gt, data.local_map, k),
        "fid_kid": note,
        "vp_over_vo": {"model": model_series, "running_map": map_series},
        "seconds_per_map": round(seconds, 4),
        "checkpoint_metadata": predictor.metadata,
    }


def predict_votes(
    predictor: Predictor,
    data: EvalData,
    *,
    k: int | None = None,
    steps: int | None = None,
    sampler: str | None = None,
    guidance: float | None = None,
    use_rgbd: bool = True,
    inpaint: bool = True,
    seed: int = 0,
    batch_size: int = 8,
    progress: bool = True,
) -> np.ndarray:
    """The model's vote (share of the K samples occupied) for every frame, (N, 40, 40, 23)."""
    clouds = data.points if (use_rgbd and predictor.conditional) else None
    n = len(data.gt)
    votes = np.empty(data.gt.shape, np.float32)
    for start in tqdm(range(0, n, batch_size), disable=not progress, desc="predict"):
        stop = min(start + batch_size, n)
        result = predictor.predict(
            data.local_map[start:stop],
            rgbd=None if clouds is None else clouds[start:stop],
            k=k,
            steps=steps,
            guidance=guidance,
            sampler=sampler,
            seed=seed + start,
            inpaint=inpaint,
        )
        votes[start:stop] = result.vote
    return votes


def calibrate_checkpoint(
    checkpoint: str | Path,
    data_dir: str | Path,
    *,
    k: int | None = None,
    steps: int | None = None,
    seed: int = 0,
    kind: str = "levels",
    progress: bool = True,
) -> Calibration:
    """Fit the vote calibration of ``checkpoint`` on the frames of ``data_dir`` (a validation
    split) at ``k`` samples and ``steps`` (default: the checkpoint's), of a ``kind`` of
    ``CALIBRATIONS`` (one table; one per bin of distance to the observed voxels; the context
    MLP), and store it in the checkpoint's metadata."""
    if kind not in CALIBRATIONS:
        raise ValueError(f"unknown calibration kind {kind!r}; choose from {CALIBRATIONS}")
    model, _, metadata = load_checkpoint(checkpoint)
    # the calibration is fitted again here: one of an older feature set need not load
    predictor = Predictor(model, {k: v for k, v in metadata.items() if k != METADATA_KEY})
    k = predictor.config.samples if k is None else k
    data = load_eval_data(data_dir)
    votes = predict_votes(predictor, data, k=k, steps=steps, seed=seed, progress=progress)
    if kind == "context":
        fitted: Calibration = ContextCalibration.fit(votes, data.gt, data.local_map, seed)
    elif kind == "distance":
        fitted = DistanceCalibration.fit(votes, data.gt, data.local_map, k)
    else:
        fitted = VoteCalibration.from_levels(calibration(votes, data.gt, data.local_map, k))
    record = {**fitted.to_dict(), "data": str(data_dir), "k": k, "steps": steps, "seed": seed}
    update_metadata(checkpoint, **{METADATA_KEY: record})
    return fitted
