"""Prediction-quality metrics on (N, 40, 40, 23) grids, in plain numpy (no downloads).

Precision / recall / F1 / IoU of occupied voxels over the whole grid and over its unobserved part,
a Gaussian-kernel MMD between sets of grids, v_p / v_o, and the paper's FID / KID (clean-fid,
only when it is installed and its Inception weights are already on disk).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

# clean-fid keeps its Inception weights here (it downloads them on first use otherwise).
CLEANFID_WEIGHTS = Path("/tmp/inception-2015-12-05.pt")
MMD_POOL = (4, 4, 4)  # average-pool blocks before the kernel: (10, 10, 6) features per grid
MMD_BANDWIDTHS = (0.05, 0.1, 0.2, 0.4)  # kernel widths on the per-feature RMS difference


def _ratio(num: int, den: int, empty: float) -> float:
    return num / den if den else empty


def occupancy_scores(
    pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None
) -> dict[str, float]:
    """Precision, recall, F1 and IoU of occupied voxels, pooled over all voxels in ``mask``.

    A score whose denominator is empty is 1.0 (nothing to find and nothing claimed).
    """
    pred, gt = np.asarray(pred, bool), np.asarray(gt, bool)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} differ in shape")
    if mask is not None:
        mask = np.broadcast_to(np.asarray(mask, bool), pred.shape)
        pred, gt = pred[mask], gt[mask]
    tp = int(np.count_nonzero(pred & gt))
    fp = int(np.count_nonzero(pred & ~gt))
    fn = int(np.count_nonzero(~pred & gt))
    return {
        "precision": _ratio(tp, tp + fp, 1.0 if fn == 0 else 0.0),
        "recall": _ratio(tp, tp + fn, 1.0 if fp == 0 else 0.0),
        "f1": _ratio(2 * tp, 2 * tp + fp + fn, 1.0),
        "iou": _ratio(tp, tp + fp + fn, 1.0),
        "tp": tp,
        "fp": fp,
        "fn": fn,
    }


def grid_scores(pred: np.ndarray, gt: np.ndarray, local_map: np.ndarray) -> dict[str, float]:
    """Whole-grid scores plus ``*_unobserved`` scores over voxels the map calls unknown (-1)."""
    whole = occupancy_scores(pred, gt)
    unobserved = occupancy_scores(pred, gt, np.asarray(local_map) < 0)
    out = {k: whole[k] for k in ("precision", "recall", "f1", "iou")}
    out.update({f"{k}_unobserved": unobserved[k] for k in ("precision", "recall", "f1", "iou")})
    return out


def pooled_features(grids: np.ndarray, pool: tuple[int, int, int] = MMD_POOL) -> np.ndarray:
    """(N, X, Y, Z) occupancy -> (N, F) occupied fractions of ``pool``-sized, zero-padded blocks."""
    grids = np.asarray(grids, np.float32)
    pad = [(0, 0)] + [(0, (-s) % p) for s, p in zip(grids.shape[1:], pool, strict=True)]
    grids = np.pad(grids, pad)
    n, x, y, z = grids.shape
    px, py, pz = pool
    blocks = grids.reshape(n, x // px, px, y // py, py, z // pz, pz)
    return blocks.mean(axis=(2, 4, 6)).reshape(n, -1)


def mmd(
    a: np.ndarray,
    b: np.ndarray,
    pool: tuple[int, int, int] = MMD_POOL,
    bandwidths: tuple[float, ...] = MMD_BANDWIDTHS,
) -> float:
    """Unbiased squared MMD between two sets of grids (lower is closer; ~0 for one distribution).

    Grids are average-pooled to block occupancy fractions; the kernel is a sum of Gaussians on the
    RMS per-feature difference, k = mean_s exp(-d^2 / (2 s^2)), so values are comparable across
    grid sizes. Needs at least two grids per set.
    """
    x, y = pooled_features(a, pool), pooled_features(b, pool)
    if len(x) < 2 or len(y) < 2:
        raise ValueError("MMD needs at least two grids in each set")

    def kernel(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        sq = (p * p).sum(1)[:, None] + (q * q).sum(1)[None] - 2.0 * p @ q.T
        d2 = np.maximum(sq, 0.0) / p.shape[1]
        return np.mean([np.exp(-d2 / (2 * s * s)) for s in bandwidths], axis=0)

    kxx, kyy, kxy = kernel(x, x), kernel(y, y), kernel(x, y)
    n, m = len(x), len(y)
    term_x = (kxx.sum() - np.trace(kxx)) / (n * (n - 1))
    term_y = (kyy.sum() - np.trace(kyy)) / (m * (m - 1))
    return float(term_x + term_y - 2.0 * kxy.mean())


def vp_over_vo(pred: np.ndarray, local_map: np.ndarray) -> np.ndarray:
    """Per grid: predicted occupied over observed occupied voxels (NaN when none is observed)."""
    pred = np.asarray(pred, bool).reshape(len(pred), -1)
    observed = (np.asarray(local_map) == 1).reshape(len(local_map), -1)
    vo = observed.sum(1).astype(np.float64)
    vp = pred.sum(1).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(vo > 0, vp / np.maximum(vo, 1), np.nan)


def fid_kid_status() -> dict[str, Any]:
    """Whether :func:`fid_kid` can run here, and if not, why (no download is ever attempted)."""
    try:
        import cleanfid  # noqa: F401
    except ImportError:
        return {"available": False, "reason": "clean-fid is not installed (pip install clean-fid)"}
    if not CLEANFID_WEIGHTS.is_file():
        return {
            "available": False,
            "reason": f"clean-fid's Inception weights are not at {CLEANFID_WEIGHTS}; clean-fid "
            "downloads them on first use, which this code never triggers",
        }
    return {"available": True}


def fid_kid(
    pred: np.ndarray, gt: np.ndarray, device: str | None = None, batch_size: int = 64
) -> dict[str, Any]:
    """The paper's FID and KID x 1000: every height slice of every grid as a 40x40 grey image.

    Runs only when :func:`fid_kid_status` says so; otherwise returns that status (with a reason).
    """
    status = fid_kid_status()
    if not status["available"]:
        return status
    from cleanfid import fid
    from PIL import Image

    from scenesense_explore.predictor.model import pick_device

    dev = pick_device(device)
    with tempfile.TemporaryDirectory() as tmp:
        dirs = []
        for name, grids in (("pred", pred), ("gt", gt)):
            folder = Path(tmp) / name
            folder.mkdir()
            for i, grid in enumerate(np.asarray(grids, bool)):
                for z in range(grid.shape[-1]):
                    image = Image.fromarray(grid[..., z].astype(np.uint8) * 255)
                    image.save(folder / f"{i:06d}_{z:02d}.png")
            dirs.append(str(folder))
        kwargs = dict(mode="clean", num_workers=0, batch_size=batch_size, device=dev)
        fid_value = fid.compute_fid(dirs[0], dirs[1], **kwargs)
        kid_value = fid.compute_kid(dirs[0], dirs[1], **kwargs)
    return {"available": True, "fid": float(fid_value), "kid_x1000": 1000.0 * float(kid_value)}
