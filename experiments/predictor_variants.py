"""Short training runs of predictor variants, one per process, for the choice on validation
(`experiments/predictor_select.py`). Each variant is a preset plus changes:

    OMP_NUM_THREADS=1 python experiments/predictor_variants.py --variant map-kw0.1 \\
        --data runs/data/train_varied --steps 1200 --out runs/predictor_variants

writes ``OUT/VARIANT/model/`` (resumable: run the same command again after a stop).
``--init-from CHECKPOINT`` starts from trained weights (a longer schedule after a short run);
``--precision bfloat16`` runs the forward pass under autocast (about 1.4x faster on this CPU).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import replace
from pathlib import Path

# name -> (preset, UNet changes, known_weight, band_weight)
VARIANTS = {
    "lean": ("lean", {}, 1.0, 1.0),  # the shipped architecture on the new data
    "map": ("lean-map", {}, 1.0, 1.0),  # the observed map as input
    "map-kw0.1": ("lean-map", {}, 0.1, 1.0),  # ... and the loss on unknown voxels mostly
    "map-wide-kw0.1": ("lean-map", {"block_out_channels": (48, 96, 128)}, 0.1, 1.0),
    # ... and the robot's height band (layers 2-10) weighing 3x the layers outside it
    "map-kw0.1-band3": ("lean-map", {}, 0.1, 3.0),
}


def variant_config(name: str):
    from scenesense_explore.predictor import preset

    base, unet_changes, _, _ = VARIANTS[name]
    config = preset(base)
    if unet_changes:
        config = replace(config, name=f"{base}-wide", unet=replace(config.unet, **unet_changes))
    return config.validate()


def main() -> None:
    from scenesense_explore.predictor import train

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", choices=tuple(VARIANTS), required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=1200)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/predictor_variants"))
    parser.add_argument("--precision", choices=("float32", "bfloat16"), default="float32")
    parser.add_argument("--init-from", type=Path, default=None)
    parser.add_argument("--checkpoint-every", type=int, default=200)
    parser.add_argument(
        "--keep-checkpoints", type=int, default=2, help="newest checkpoints kept (curves: more)"
    )
    args = parser.parse_args()
    result = train(
        args.data,
        variant_config(args.variant),
        args.out / args.variant,
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        warmup=args.warmup,
        seed=args.seed,
        known_weight=VARIANTS[args.variant][2],
        band_weight=VARIANTS[args.variant][3],
        checkpoint_every=args.checkpoint_every,
        keep_checkpoints=args.keep_checkpoints,
        precision=args.precision,
        init_from=args.init_from,
        metadata={"command": "python " + shlex.join(sys.argv), "variant": args.variant},
    )
    print(result.model_dir, f"{result.wall_s:.0f} s")


if __name__ == "__main__":
    main()
