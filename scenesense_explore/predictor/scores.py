"""Prediction scores a planner cares about, over the part of the crop the map has not
observed: in the robot's height band voxel by voxel and as 2-D columns (what a ground robot
plans on), the false-free rate (an obstacle predicted free: a collision risk) and the
false-occupied rate (free space predicted occupied: a detour), and the calibration of the
vote. Plain numpy on (N, 40, 40, 23) grids whose layer 0 is the floor slab."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numba
import numpy as np

from scenesense_explore.mapping.completion import TRIVIAL_RULES
from scenesense_explore.mapping.occupancy import OCCUPIED, UNKNOWN
from scenesense_explore.predictor.metrics_eval import grid_scores

BAND_LAYERS = slice(2, 11)  # 0.1-1.0 m above the floor: the robot's body (layers 2-10)
DISTANCE_EDGES_M = (0.2, 0.5, 1.0)  # bins of distance to the nearest observed voxel


def error_rates(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """False-free rate (truth occupied, predicted free), false-occupied rate (truth free,
    predicted occupied), F1 of occupied and the counts, over ``mask``. A rate whose
    denominator is empty is None."""
    p, t = np.asarray(pred, bool)[mask], np.asarray(truth, bool)[mask]
    tp, fn = int(np.count_nonzero(p & t)), int(np.count_nonzero(~p & t))
    fp, tn = int(np.count_nonzero(p & ~t)), int(np.count_nonzero(~p & ~t))
    return {
        "false_free": fn / (tp + fn) if tp + fn else None,
        "false_occupied": fp / (fp + tn) if fp + tn else None,
        "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else None,
        "occupied": tp + fn,
        "free": fp + tn,
    }


def planner_scores(pred: np.ndarray, gt: np.ndarray, local_map: np.ndarray) -> dict[str, Any]:
    """Band and column error rates over the unobserved part.

    ``band``: voxels of the height band the map calls unknown. ``columns``: a column is
    occupied when any band voxel is; scored over the columns the map leaves unresolved (no
    band voxel observed occupied, at least one unknown)."""
    local_map = np.asarray(local_map)
    band_map, band_pred, band_gt = (a[..., BAND_LAYERS] for a in (local_map, pred, gt))
    unknown = band_map == UNKNOWN
    unresolved = ~(band_map == OCCUPIED).any(axis=-1) & unknown.any(axis=-1)
    return {
        "band": error_rates(band_pred, band_gt, unknown),
        "columns": error_rates(band_pred.any(axis=-1), band_gt.any(axis=-1), unresolved),
    }


def all_scores(pred: np.ndarray, gt: np.ndarray, local_map: np.ndarray) -> dict[str, Any]:
    """Whole-grid and unobserved-part scores (``grid_scores``) plus ``planner_scores``."""
    return {**grid_scores(pred, gt, local_map), **planner_scores(pred, gt, local_map)}


def trivial_scores(gt: np.ndarray, local_map: np.ndarray) -> dict[str, dict[str, Any]]:
    """Every trivial rule of ``mapping.completion`` scored like the model."""
    return {
        name: all_scores(rule(local_map), gt, local_map) for name, rule in TRIVIAL_RULES.items()
    }


def distance_to_observed(local_map: np.ndarray, voxel_size: float) -> np.ndarray:
    """Metres from every voxel of (N, 40, 40, 23) maps to the nearest observed one (0 for the
    observed voxels themselves, inf in a map that observed nothing)."""
    return distance_to_mask(np.asarray(local_map) != UNKNOWN, voxel_size)


def distance_to_mask(observed: np.ndarray, voxel_size: float) -> np.ndarray:
    """:func:`distance_to_observed` from (N, 40, 40, 23) masks of the observed voxels: the
    exact Euclidean distance transform (equal to scipy's ``distance_transform_edt``, in a
    third of its time on these windows)."""
    observed = np.ascontiguousarray(observed, bool)
    if observed.ndim != 4:
        raise ValueError(f"masks must be (N, X, Y, Z), got shape {observed.shape}")
    return (np.sqrt(_squared_distances(observed)) * voxel_size).astype(np.float32)


@numba.njit(cache=True)
def _lower_envelope(f, out, sites, bounds):  # pragma: no cover - numba
    """``out[q] = min_p f[p] + (q - p)^2`` over the finite ``f[p]`` of one line (inf when
    none): Felzenszwalb and Huttenlocher's lower envelope of parabolas, in linear time."""
    k = -1
    for q in range(f.shape[0]):
        if not np.isfinite(f[q]):
            continue
        height = f[q] + q * q
        while k >= 0:
            p = sites[k]
            crossing = (height - (f[p] + p * p)) / (2.0 * (q - p))
            if crossing > bounds[k]:
                break
            k -= 1
        k += 1
        sites[k] = q
        if k == 0:
            bounds[k] = -np.inf
        else:
            p = sites[k - 1]
            bounds[k] = (height - (f[p] + p * p)) / (2.0 * (q - p))
    if k < 0:
        out[:] = np.inf
        return
    bounds[k + 1] = np.inf
    j = 0
    for q in range(f.shape[0]):
        while bounds[j + 1] < q:
            j += 1
        p = sites[j]
        out[q] = (q - p) * (q - p) + f[p]


@numba.njit(cache=True)
def _squared_distances(mask):  # pragma: no cover - numba
    """Squared voxel distance from every voxel of (N, X, Y, Z) windows to the nearest True
    one of its window, axis by axis (inf in a window with none)."""
    n, nx, ny, nz = mask.shape
    d = np.empty(mask.shape, np.float64)
    longest = max(nx, ny, nz)
    f, out = np.empty(longest), np.empty(longest)
    sites, bounds = np.empty(longest, np.int64), np.empty(longest + 1)
    for b in range(n):
        for i in range(nx):
            for j in range(ny):
                for k in range(nz):
                    f[k] = 0.0 if mask[b, i, j, k] else np.inf
                _lower_envelope(f[:nz], out[:nz], sites, bounds)
                d[b, i, j, :] = out[:nz]
        for i in range(nx):
            for k in range(nz):
                f[:ny] = d[b, i, :, k]
                _lower_envelope(f[:ny], out[:ny], sites, bounds)
                d[b, i, :, k] = out[:ny]
        for j in range(ny):
            for k in range(nz):
                f[:nx] = d[b, :, j, k]
                _lower_envelope(f[:nx], out[:nx], sites, bounds)
                d[b, :, j, k] = out[:nx]
    return d


def bin_distances(
    distance_m: np.ndarray, edges_m: tuple[float, ...] = DISTANCE_EDGES_M
) -> np.ndarray:
    """Each distance's bin: 0 up to ``edges_m[0]``, i for (``edges_m[i - 1]``, ``edges_m[i]``],
    ``len(edges_m)`` beyond the last edge. An edge belongs to the bin below it; the micrometre
    added to the edges absorbs the rounding of whole-voxel distances in float32 (2 x 0.1 m is
    0.2000000030)."""
    edges = np.asarray(edges_m, np.float64) + 1e-6
    return np.digitize(distance_m, edges, right=True)


def distance_bins(
    local_map: np.ndarray, voxel_size: float, edges_m: tuple[float, ...] = DISTANCE_EDGES_M
) -> np.ndarray:
    """Every voxel's :func:`bin_distances` bin of distance to the nearest observed voxel."""
    return bin_distances(distance_to_observed(local_map, voxel_size), edges_m)


def distance_spans(edges_m: tuple[float, ...] = DISTANCE_EDGES_M) -> list[tuple]:
    """(from_m, to_m) of each distance bin; the last one's to_m is None (no upper bound)."""
    return list(zip((0.0, *edges_m), (*edges_m, None), strict=True))


def span_label(from_m: float, to_m: float | None) -> str:
    """A distance bin as text: "0.2-0.5", or "> 1.0" for the open last bin (metres)."""
    return f"> {from_m:.1f}" if to_m is None else f"{from_m:.1f}-{to_m:.1f}"


def band_errors_by_distance(
    pred: np.ndarray,
    gt: np.ndarray,
    local_map: np.ndarray,
    voxel_size: float,
    edges_m: tuple[float, ...] = DISTANCE_EDGES_M,
) -> list[dict[str, Any]]:
    """Band error rates of the unknown voxels binned by their distance to the nearest observed
    voxel: how the prediction degrades away from what the robot has seen. Each bin's row has
    ``from_m``/``to_m`` (None: no upper bound) and the ``error_rates`` of its voxels."""
    local_map = np.asarray(local_map)
    bins = distance_bins(local_map, voxel_size, edges_m)[..., BAND_LAYERS]
    unknown = local_map[..., BAND_LAYERS] == UNKNOWN
    pred, gt = np.asarray(pred)[..., BAND_LAYERS], np.asarray(gt)[..., BAND_LAYERS]
    return [
        {"from_m": lo, "to_m": hi, **error_rates(pred, gt, unknown & (bins == i))}
        for i, (lo, hi) in enumerate(distance_spans(edges_m))
    ]


def band_unknown(
    values: np.ndarray, gt: np.ndarray, local_map: np.ndarray, where: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``values`` and the truth at the band's voxels the map calls unknown (and ``where``, a
    mask of the grids, if given), flattened: what every reliability score reads."""
    band = np.asarray(local_map)[..., BAND_LAYERS] == UNKNOWN
    if where is not None:
        band &= np.asarray(where)[..., BAND_LAYERS]
    return np.asarray(values)[..., BAND_LAYERS][band], np.asarray(gt, bool)[..., BAND_LAYERS][band]


def calibration(
    vote: np.ndarray,
    gt: np.ndarray,
    local_map: np.ndarray,
    k: int,
    where: np.ndarray | None = None,
) -> list[dict]:
    """Reliability of the vote in the band's unknown voxels (and ``where``, a mask of the
    grids, if given): for each level i / k, how many voxels got it and what share of them is
    truly occupied."""
    votes, truth = band_unknown(vote, gt, local_map, where)
    levels = np.rint(votes * k).astype(int)
    out = []
    for level in range(k + 1):
        sel = levels == level
        n = int(sel.sum())
        share = float(truth[sel].mean()) if n else None
        out.append({"vote": level / k, "voxels": n, "occupied_share": share})
    return out


def reliability(
    probability: np.ndarray, gt: np.ndarray, local_map: np.ndarray, bins: int = 10
) -> dict[str, Any]:
    """How well a probability of occupancy predicts the truth in the band's unknown voxels:
    the Brier score (mean squared error), the expected calibration error (over ``bins`` equal
    bins of probability, the voxel-weighted mean |mean probability - share occupied|) and the
    rows behind it."""
    p, truth = band_unknown(np.asarray(probability, np.float64), gt, local_map)
    if not len(p):
        raise ValueError("no unknown band voxels to score")
    which = np.minimum((p * bins).astype(int), bins - 1)
    counts = np.bincount(which, minlength=bins)
    mean_p = np.bincount(which, p, minlength=bins) / np.maximum(counts, 1)
    share = np.bincount(which, truth, minlength=bins) / np.maximum(counts, 1)
    rows = [
        {
            "from": i / bins,
            "voxels": int(n),
            "mean_probability": float(m),
            "occupied_share": float(o),
        }
        for i, (n, m, o) in enumerate(zip(counts, mean_p, share, strict=True))
        if n
    ]
    return {
        "brier": float(np.mean((p - truth) ** 2)),
        "ece": float(np.sum(counts * np.abs(mean_p - share)) / len(p)),
        "voxels": len(p),
        "rows": rows,
    }


def called_free(
    probability: np.ndarray, gt: np.ndarray, local_map: np.ndarray, below: float
) -> dict[str, Any]:
    """The band's unknown voxels a planner calls free (probability below ``below``): their
    share of all of them and the share of them truly occupied (a collision risk)."""
    p, truth = band_unknown(probability, gt, local_map)
    free = p < below
    n = int(free.sum())
    return {
        "below": below,
        "share_called_free": n / len(p) if len(p) else None,
        "occupied_share": float(truth[free].mean()) if n else None,
    }


def score_at(scores: Mapping[str, Any], key: str) -> Any:
    """A nested score by dotted key, e.g. ``band.false_free``."""
    for part in key.split("."):
        scores = scores[part]
    return scores


def best_trivial(trivial: Mapping[str, Mapping[str, Any]], key: str = "f1_unobserved") -> str:
    """The trivial rule with the highest ``key`` (the one the model must beat)."""
    return max(trivial, key=lambda name: trivial[name][key])
