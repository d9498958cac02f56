"""Which votes and which context MLP make the best probability? On the validation split only:
each ``--variant`` names cached votes of the same frames (``vote_context.py --cache``) and the
MLP's fitting voxels and hidden units; each is cross-fitted over houses as in
``vote_context.py`` (fit on half of the houses, scored on the other half, both ways). Reported:
every variant's band rates and F1 at every threshold, the thresholds meeting the goal, and its
differences to the first variant at each one's best threshold and at ``--threshold``, with 95 %
intervals over houses.

    python experiments/context_compare.py --val runs/data/val --stride 2 \\
        --variant v4=runs/vote_context/v4_val24_votes.npz \\
        --variant v4-wide=runs/vote_context/v4_val24_votes.npz:4000000:64 \\
        --out experiments/results/predictor_v5/capacity
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from predictor_paired import frame_counts, paired_intervals
from vote_context import (
    cached_votes,
    context_fit,
    cross_fit_parser,
    cross_fitted,
    plot,
    record_head,
    score_all,
    validation_frames,
)


@dataclass(frozen=True)
class Variant:
    """Cached votes and the context MLP fitted on them."""

    name: str
    cache: Path
    voxels: int
    hidden: int

    @classmethod
    def parse(cls, text: str) -> Variant:
        """``NAME=CACHE[:VOXELS:HIDDEN]`` (default: the shipped fit's voxels and units)."""
        from scenesense_explore.predictor.context import FIT_VOXELS, HIDDEN

        name, sep, rest = text.partition("=")
        parts = rest.split(":")
        if not sep or not name or len(parts) not in (1, 3):
            raise SystemExit(f"--variant wants NAME=CACHE[:VOXELS:HIDDEN], got {text!r}")
        try:
            voxels, hidden = (
                (int(p) for p in parts[1:]) if len(parts) == 3 else (FIT_VOXELS, HIDDEN)
            )
        except ValueError:
            raise SystemExit(
                f"--variant wants whole numbers of voxels and units: {text!r}"
            ) from None
        if voxels < 1 or hidden < 1:
            raise SystemExit(f"--variant wants positive voxels and units: {text!r}")
        return cls(name, Path(parts[0]), voxels, hidden)


def main() -> None:
    parser = cross_fit_parser(__doc__.splitlines()[0])
    parser.add_argument("--variant", action="append", required=True, type=Variant.parse)
    parser.add_argument("--threshold", type=float, default=0.38, help="the planner's threshold")
    args = parser.parse_args()
    names = [v.name for v in args.variant]
    if len(set(names)) != len(names):
        raise SystemExit(f"--variant names must differ, got {names}")
    data, house, unknown, band, held_out = validation_frames(args)
    scores = {
        v.name: cross_fitted(
            context_fit(args.seed, v.voxels, v.hidden),
            cached_votes(v.cache, data.gt.shape),
            data,
            unknown,
            held_out,
        )
        for v in args.variant
    }
    results, summaries, at_best = score_all(scores, data, unknown, band)
    at_threshold = {
        name: frame_counts(score, data.gt, data.local_map, args.threshold - 1e-6)
        for name, score in scores.items()
    }
    first = names[0]
    record = {
        **record_head(args, house),
        "variants": [
            {"name": v.name, "cache": str(v.cache), "voxels": v.voxels, "hidden": v.hidden}
            for v in args.variant
        ],
        "threshold": args.threshold,
        "summary": summaries,
        "differences_at_best": {
            name: paired_intervals(at_best[first], at_best[name], house) for name in names[1:]
        },
        "differences_at_threshold": {
            name: paired_intervals(at_threshold[first], at_threshold[name], house)
            for name in names[1:]
        },
        "curves": results,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "compare.json").write_text(json.dumps(record, indent=2))
    plot(results, args.out / "compare.png")
    print(json.dumps({k: record[k] for k in ("summary", "differences_at_threshold")}))


if __name__ == "__main__":
    main()
