"""Which K samples make the best occupancy probability, at the shipped model's cost? On the
validation split only, three votes of the checkpoint's K samples per frame:

- ``vote``: the shipped vote, the share of the K samples occupied (their final values > 0);
- ``soft vote``: the mean of the same K samples' final values mapped from [-1, 1] to [0, 1]
  (a few-step DPM-Solver++ ends on a clamped x0 estimate, not on a binary grid);
- ``dihedral vote``: one sample from each of the 8 rotations / mirror images of the window
  (the training augmentation's group), turned back and voted: K = 8 draws, the same batch.

Each is scored raw and through the context MLP cross-fitted over houses as in
``vote_context.py`` (fit on half of the houses, scored on the other half, both ways), with the
differences to the shipped vote through the same MLP and their 95 % intervals over houses.

    python experiments/vote_sources.py --val runs/data/val --stride 2 \\
        --cache runs/vote_sources/votes.npz --out experiments/results/predictor_v4/vote_sources
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from predictor_paired import paired_intervals
from vote_context import (
    context_fit,
    cross_fit_parser,
    cross_fitted,
    record_head,
    score_all,
    validation_votes,
)

BATCH = 8  # frames per prediction call
VIEWS = tuple((turns, mirror) for mirror in (False, True) for turns in range(4))


def view(grids: np.ndarray, turns: int, mirror: bool) -> np.ndarray:
    """(..., 40, 40, 23) windows turned ``turns`` x 90 degrees in x-y, then mirrored in x."""
    grids = np.rot90(grids, turns, axes=(-3, -2))
    return np.ascontiguousarray(np.flip(grids, axis=-3) if mirror else grids)


def unview(grids: np.ndarray, turns: int, mirror: bool) -> np.ndarray:
    """The inverse of :func:`view`."""
    grids = np.flip(grids, axis=-3) if mirror else grids
    return np.rot90(grids, -turns, axes=(-3, -2))


def binary_and_soft(predictor, maps: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The binary and the soft vote of the same K samples of each map (the sampling of
    ``Predictor.predict``, keeping the samples' final values)."""
    import torch

    from scenesense_explore.predictor.model import from_model_layout, to_model_layout
    from scenesense_explore.predictor.sampling import sample_occupancy

    k, config = predictor.config.samples, predictor.config
    observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(maps)))
    x = sample_occupancy(
        predictor.denoiser(),
        observed.repeat_interleave(k, dim=0),
        sampler=config.sampler,
        steps=config.steps,
        generator=torch.Generator().manual_seed(seed),
    )
    values = from_model_layout(x.float().numpy()).reshape(len(maps), k, *maps.shape[1:])
    binary = (values > 0).mean(axis=1, dtype=np.float32)
    soft = ((values.clip(-1, 1) + 1) / 2).mean(axis=1, dtype=np.float32)
    return binary, soft


def dihedral(predictor, maps: np.ndarray, seed: int) -> np.ndarray:
    """One sample of each of the 8 views of each map in one batch, turned back and voted."""
    batch = np.concatenate([view(maps, *v) for v in VIEWS])
    samples = (
        predictor.predict(batch, k=1, seed=seed)
        .samples[:, 0]
        .reshape(len(VIEWS), len(maps), *maps.shape[1:])
    )
    turned = [unview(s, *v) for s, v in zip(samples, VIEWS, strict=True)]
    return np.mean(turned, axis=0, dtype=np.float32)


def make_votes(checkpoint: Path, local_map: np.ndarray, seed: int) -> dict[str, np.ndarray]:
    """Every frame's three votes (``vote``, ``soft``, ``dihedral``)."""
    from tqdm import tqdm

    from scenesense_explore.predictor import Predictor

    predictor = Predictor.load(checkpoint)
    if predictor.config.samples != len(VIEWS):
        raise SystemExit(f"the dihedral vote needs K = {len(VIEWS)} samples")
    out = {name: np.empty(local_map.shape, np.float32) for name in ("votes", "soft", "dihedral")}
    for start in tqdm(range(0, len(local_map), BATCH), desc="votes"):
        maps, rows = local_map[start : start + BATCH], slice(start, start + BATCH)
        out["votes"][rows], out["soft"][rows] = binary_and_soft(predictor, maps, seed + start)
        out["dihedral"][rows] = dihedral(predictor, maps, seed + start)
    return out


def main() -> None:
    from scenesense_explore.predictor import load_eval_data

    args = cross_fit_parser(__doc__.splitlines()[0]).parse_args()
    if args.cache is None:
        raise SystemExit("--cache is needed: it holds the three votes")
    if not args.cache.is_file():
        frames = load_eval_data(args.val).local_map[:: args.stride]
        args.cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(args.cache, **make_votes(args.checkpoint, frames, args.seed))
    data, house, votes, unknown, band, held_out = validation_votes(args)
    cached = np.load(args.cache)

    def context(vote: np.ndarray) -> np.ndarray:
        return cross_fitted(context_fit(args.seed), vote, data, unknown, held_out)

    raw = {"vote": votes, "soft vote": cached["soft"], "dihedral vote": cached["dihedral"]}
    scores = raw | {f"context MLP on {name}": context(v) for name, v in raw.items()}
    results, summaries, at_best = score_all(scores, data, unknown, band)
    base = at_best["context MLP on vote"]
    record = {
        **record_head(args, house),
        "summary": summaries,
        "differences_at_best_vs_context_mlp_on_vote": {
            name: paired_intervals(base, at_best[f"context MLP on {name}"], house)
            for name in ("soft vote", "dihedral vote")
        },
        "curves": results,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "vote_sources.json").write_text(json.dumps(record, indent=2))
    keys = ("summary", "differences_at_best_vs_context_mlp_on_vote")
    print(json.dumps({k: record[k] for k in keys}, indent=2))


if __name__ == "__main__":
    main()
