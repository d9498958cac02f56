"""A learned 3-D refiner of the vote against the context MLP, on the validation split only:
a small dilated 3-D convolution net reads each window's vote, observed-occupied and
observed-free masks (and the context MLP's distance features) and outputs a probability per
voxel, fitted with the logistic loss on the unknown voxels of half of the houses and scored
on the other half, both ways, on the same cached votes and folds as ``vote_context.py``, so
the two are paired. Not shipped: it answers whether learned features beat the hand-made ones.

    python experiments/vote_refiner.py --val runs/data/val --stride 2 \\
        --checkpoint runs/ft_models/ft17_train_400 --cache runs/vote_context/ft400_votes.npz \\
        --out experiments/results/predictor_v4/refiner
"""

from __future__ import annotations

import json
import sys
import time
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

CHANNELS = 16
DILATIONS = (1, 2, 4, 1)
EPOCHS = 12
BATCH = 8
LR = 2e-3


def inputs(votes: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(N, 6, 40, 40, 23): vote, observed occupied, observed free, and the distances to
    observed, observed-occupied and observed-free space of the context features."""
    from scenesense_explore.predictor.config import VOXEL_SIZE_M
    from scenesense_explore.predictor.context import CONTEXT_FEATURES, context_planes

    planes = context_planes(votes, observed, VOXEL_SIZE_M)
    names = ("distance_observed_m", "distance_observed_occupied_m", "distance_observed_free_m")
    occupied = observed & (votes >= 0.5)
    channels = [votes, occupied, observed & ~occupied]
    channels += [planes[CONTEXT_FEATURES.index(n)] for n in names]
    return np.stack(channels, axis=1).astype(np.float32)


def build_net(in_channels: int):
    import torch

    layers, width = [], in_channels
    for d in DILATIONS:
        layers += [torch.nn.Conv3d(width, CHANNELS, 3, padding=d, dilation=d), torch.nn.SiLU()]
        width = CHANNELS
    layers.append(torch.nn.Conv3d(width, 1, 1))
    return torch.nn.Sequential(*layers)


def fit_and_predict(x_fit, y_fit, mask_fit, x_held, seed: int) -> np.ndarray:
    """Train on (x_fit, y_fit) with the loss on ``mask_fit`` voxels; probabilities of x_held."""
    import torch

    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = build_net(x_fit.shape[1])
        opt = torch.optim.Adam(net.parameters(), lr=LR)
        x, y, m = (torch.from_numpy(a) for a in (x_fit, y_fit.astype(np.float32), mask_fit))
        order = torch.Generator().manual_seed(seed)
        steps = EPOCHS * ((len(x) + BATCH - 1) // BATCH)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
        for _ in range(EPOCHS):
            for idx in torch.randperm(len(x), generator=order).split(BATCH):
                logits = net(x[idx])[:, 0]
                loss = torch.nn.functional.binary_cross_entropy_with_logits(
                    logits[m[idx]], y[idx][m[idx]]
                )
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
        with torch.no_grad():
            held = torch.from_numpy(x_held)
            return np.concatenate(
                [
                    torch.sigmoid(net(held[i : i + 16])[:, 0]).numpy()
                    for i in range(0, len(held), 16)
                ]
            )


def main() -> None:
    from scenesense_explore.predictor import Predictor

    args = cross_fit_parser(__doc__.splitlines()[0]).parse_args()
    Predictor.load(args.checkpoint)  # a bad checkpoint fails before the votes are made
    data, house, votes, unknown, band, held_out = validation_votes(args)
    x = inputs(votes, ~unknown)
    context = cross_fitted(context_fit(args.seed), votes, data, unknown, held_out)
    refined = np.empty(votes.shape, np.float32)
    seconds = 0.0
    for i, test in enumerate(held_out):
        t0 = time.perf_counter()
        refined[test] = fit_and_predict(
            x[~test], data.gt[~test], unknown[~test], x[test], seed=args.seed + i
        )
        seconds += time.perf_counter() - t0
    refined = np.where(unknown, refined, votes)
    scores = {"vote": votes, "context MLP": context, "3-D refiner": refined}
    results, summaries, at_best = score_all(scores, data, unknown, band)
    record = {
        **record_head(args, house),
        "refiner": {"channels": CHANNELS, "dilations": DILATIONS, "epochs": EPOCHS, "lr": LR},
        "refiner_fit_s": round(seconds, 1),
        "summary": summaries,
        "refiner_minus_context_at_best": paired_intervals(
            at_best["context MLP"], at_best["3-D refiner"], house
        ),
        "curves": results,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "refiner.json").write_text(json.dumps(record, indent=2))
    print(
        json.dumps({k: record[k] for k in ("summary", "refiner_minus_context_at_best")}, indent=2)
    )


if __name__ == "__main__":
    main()
