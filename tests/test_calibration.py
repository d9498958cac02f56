import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenesense_explore.predictor.calibration import DistanceCalibration, VoteCalibration
from scenesense_explore.predictor.context import (
    CONTEXT_FEATURES,
    ContextCalibration,
    context_features,
    context_planes,
)
from scenesense_explore.predictor.scores import calibration


def test_fit_recovers_the_share_per_level_and_maps_votes():
    rng = np.random.default_rng(0)
    k = 4
    vote = rng.integers(0, k + 1, size=(20, 40, 40, 23)) / k
    truth = rng.random(vote.shape) < 0.1 + 0.8 * vote  # P(occupied) = 0.1 + 0.8 vote
    local_map = np.full(vote.shape, -1, np.int8)
    cal = VoteCalibration.from_levels(calibration(vote, truth, local_map, k))
    np.testing.assert_allclose(cal.probability, 0.1 + 0.8 * np.linspace(0, 1, k + 1), atol=0.01)
    mapped = cal(np.array([0.0, 0.125, 1.0]))
    assert mapped.dtype == np.float32 and mapped[0] < mapped[1] < mapped[2]
    assert VoteCalibration.from_dict(cal.to_dict()).votes == cal.votes


@settings(max_examples=50, deadline=None)
@given(
    shares=st.lists(st.floats(0, 1), min_size=3, max_size=9),
    counts=st.lists(st.integers(0, 1000), min_size=9, max_size=9),
)
def test_fitted_probabilities_never_decrease(shares, counts):
    n = len(shares)
    levels = [
        {
            "vote": i / (n - 1),
            "voxels": counts[i],
            "occupied_share": shares[i] if counts[i] else None,
        }
        for i in range(n)
    ]
    if sum(counts[:n]) == 0:
        with pytest.raises(ValueError, match="no voxels"):
            VoteCalibration.from_levels(levels)
        return
    cal = VoteCalibration.from_levels(levels)
    assert np.all(np.diff(cal.probability) >= -1e-12)
    # pooling keeps the voxel-weighted mean share
    w = np.array(counts[:n], float)
    fitted = np.array(cal.probability)
    raw = np.array([s if c else 0.0 for s, c in zip(shares, counts[:n], strict=True)])
    assert np.isclose((fitted * w).sum(), (raw * w).sum())


def test_bad_tables_are_refused():
    with pytest.raises(ValueError):
        VoteCalibration((0.0, 1.0), (0.6, 0.4))
    with pytest.raises(ValueError):
        VoteCalibration((0.0, 0.5), (0.1, 0.4))
    with pytest.raises(ValueError, match="invalid"):
        VoteCalibration.from_dict({"votes": [0, 1]})


@pytest.mark.parametrize("kind", ["levels", "distance", "context"])
def test_calibrate_checkpoint_stores_the_table_and_the_planner_reads_it(
    tmp_path, kind, tiny_checkpoint
):
    import torch

    from scenesense_explore.cli import main
    from scenesense_explore.predictor import Predictor, write_shard

    torch.set_num_threads(1)
    ckpt = tiny_checkpoint()
    rng = np.random.default_rng(0)
    gt = rng.random((4, 40, 40, 23)) < 0.3
    local_map = np.where(rng.random(gt.shape) < 0.5, gt.astype(np.int8), -1).astype(np.int8)
    write_shard(tmp_path / "val" / "a.npz", local_map, gt)
    assert Predictor.load(ckpt).calibration is None
    # a stored context calibration of another feature set does not load, and is fitted anew
    from scenesense_explore.predictor.checkpoint import update_metadata

    update_metadata(ckpt, vote_calibration={"kind": "context", "features": ["vote"]})
    with pytest.raises(ValueError, match="invalid context calibration"):
        Predictor.load(ckpt)
    args = ["calibrate", "--checkpoint", str(ckpt), "--data", str(tmp_path / "val")]
    assert main(args + ["--kind", kind]) == 0
    predictor = Predictor.load(ckpt)
    cal = predictor.calibration
    assert predictor.metadata["vote_calibration"]["data"] == str(tmp_path / "val")
    if kind != "levels":
        if kind == "distance":
            assert isinstance(cal, DistanceCalibration) and len(cal.tables) == 4
        else:
            assert isinstance(cal, ContextCalibration)
        window = rng.integers(0, 5, size=(2, 40, 40, 23)).astype(np.float32) / 4
        seen = local_map[:2] != -1
        window[seen] = local_map[:2][seen]
        np.testing.assert_array_equal(predictor.probability(window, seen), cal.apply(window, seen))
        return
    assert cal is not None and len(cal.votes) == 5 and sum(cal.voxels) > 0
    # observed voxels keep their 0 / 1; unknown ones are mapped
    vote = np.array([0.0, 1.0, 0.0, 0.5], np.float32)
    observed = np.array([True, True, False, False])
    prob = predictor.probability(vote, observed)
    assert prob[0] == 0.0 and prob[1] == 1.0
    np.testing.assert_allclose(prob[2:], cal(vote[2:]))
    # the planner's diffusion source reads probabilities unless told not to
    from scenesense_explore.mapping import MapConfig, OccupancyMap
    from scenesense_explore.runners.prediction import DiffusionSource

    occ = OccupancyMap(MapConfig())
    centers = np.array([[0.0, 0.0]])
    raw = DiffusionSource(2, None, str(ckpt), calibrated=False).predict_windows(occ, centers, 0)
    mapped = DiffusionSource(2, None, str(ckpt)).predict_windows(occ, centers, 0)
    np.testing.assert_allclose(mapped.vote, cal(raw.vote))


def distance_world(seed: int, n: int = 12):
    """Maps observed up to x = 9, votes at random levels, and truth whose share occupied
    depends on the vote and on the bin of distance to the observed part."""
    from scenesense_explore.predictor.config import VOXEL_SIZE_M
    from scenesense_explore.predictor.scores import distance_bins

    rng = np.random.default_rng(seed)
    local_map = np.full((n, 40, 40, 23), -1, np.int8)
    local_map[:, :10] = 0
    vote = rng.integers(0, 5, size=local_map.shape) / 4
    bins = distance_bins(local_map, VOXEL_SIZE_M)
    share = np.array([0.9, 0.6, 0.3, 0.1])[bins] * vote + 0.05
    truth = rng.random(vote.shape) < share
    return vote, truth, local_map, bins


def test_distance_calibration_recovers_the_share_per_bin_and_level():
    from scenesense_explore.predictor.calibration import DistanceCalibration

    vote, truth, local_map, _ = distance_world(0)
    cal = DistanceCalibration.fit(vote, truth, local_map, k=4, prior_voxels=0)
    levels = np.linspace(0, 1, 5)
    for slope, table in zip((0.9, 0.6, 0.3, 0.1), cal.tables, strict=True):
        np.testing.assert_allclose(table.probability, slope * levels + 0.05, atol=0.03)
    # the same vote reads lower far from what was seen
    observed = local_map != -1
    prob = cal.apply(np.where(observed, 0.0, 0.75).astype(np.float32), observed)
    assert prob[0, 11, 5, 5] > prob[0, 13, 5, 5] > prob[0, 16, 5, 5] > prob[0, 30, 5, 5]
    assert (prob[observed] == 0).all()


def test_a_sparse_distance_bin_stays_near_the_pooled_table():
    from scenesense_explore.predictor.calibration import DistanceCalibration

    vote, truth, local_map, bins = distance_world(1, n=2)
    far = bins == 3
    truth[far & (vote == 1.0)] = False  # few voxels that disagree with the rest
    free = DistanceCalibration.fit(vote, truth, local_map, k=4, prior_voxels=0)
    pulled = DistanceCalibration.fit(vote, truth, local_map, k=4, prior_voxels=1e9)
    pooled = VoteCalibration.from_levels(calibration(vote, truth, local_map, 4))
    np.testing.assert_allclose(pulled.tables[3].probability, pooled.probability, atol=1e-6)
    assert free.tables[3].probability[-1] < pulled.tables[3].probability[-1]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), batched=st.booleans())
def test_distance_calibration_keeps_observed_voxels_and_round_trips(seed, batched):
    from scenesense_explore.predictor.calibration import (
        DistanceCalibration,
        calibration_from_dict,
    )

    rng = np.random.default_rng(seed)
    tables = tuple(
        VoteCalibration((0.0, 0.5, 1.0), tuple(np.sort(rng.random(3)).round(4))) for _ in range(3)
    )
    cal = DistanceCalibration((0.2, 0.5), tables)
    assert calibration_from_dict(cal.to_dict()) == cal
    shape = (2, 40, 40, 23) if batched else (40, 40, 23)
    vote = rng.integers(0, 3, size=shape).astype(np.float32) / 2
    observed = rng.random(shape) < rng.random()
    vote[observed] = np.round(vote[observed])  # observed voxels carry their 0 or 1
    prob = cal.apply(vote, observed)
    np.testing.assert_array_equal(prob[observed], vote[observed])
    assert prob.dtype == np.float32 and prob.min() >= 0 and prob.max() <= 1


def test_bad_distance_calibrations_are_refused():
    from scenesense_explore.predictor.calibration import (
        DistanceCalibration,
        calibration_from_dict,
    )

    table = VoteCalibration((0.0, 1.0), (0.1, 0.9))
    with pytest.raises(ValueError, match="tables"):
        DistanceCalibration((0.2, 0.5), (table, table))
    with pytest.raises(ValueError, match="increasing"):
        DistanceCalibration((0.5, 0.2), (table,) * 3)
    with pytest.raises(ValueError, match="invalid distance"):
        calibration_from_dict({"tables": [table.to_dict()]})
    with pytest.raises(ValueError, match="matching windows"):
        DistanceCalibration((0.2,), (table, table)).apply(np.zeros(4), np.zeros(4, bool))


# ---------------------------------------------------------------------- context MLP
def context_world(seed: int, n: int = 16):
    """Maps observed up to x = 9 and noisy votes of a truth of solid blocks: a voxel's
    neighbours' votes say more about it than its own vote does."""
    rng = np.random.default_rng(seed)
    blocks = rng.random((n, 10, 10, 23)) < 0.35
    truth = blocks.repeat(4, axis=1).repeat(4, axis=2)
    local_map = np.full(truth.shape, -1, np.int8)
    local_map[:, :10] = truth[:, :10]
    k = 4
    samples = rng.random((k, *truth.shape)) < np.where(truth, 0.6, 0.3)
    vote = samples.mean(0).astype(np.float32)
    observed = local_map != -1
    vote[observed] = local_map[observed]
    return vote, truth, local_map, k


def log_loss(prob: np.ndarray, truth: np.ndarray) -> float:
    prob = np.clip(prob, 1e-4, 1 - 1e-4)
    return float(-np.mean(np.where(truth, np.log(prob), np.log(1 - prob))))


def test_context_calibration_reads_the_neighbourhood_better_than_a_vote_table():
    import torch

    vote, truth, local_map, k = context_world(0)
    state = torch.random.get_rng_state()
    context = ContextCalibration.fit(vote, truth, local_map, seed=0, voxels=300_000)
    assert torch.equal(torch.random.get_rng_state(), state)  # global RNG untouched
    table = VoteCalibration.from_levels(calibration(vote, truth, local_map, k))
    held_vote, held_truth, held_map, _ = context_world(1, n=4)
    observed = held_map != -1
    unknown = ~observed
    by_context = context.apply(held_vote, observed)[unknown]
    by_table = table.apply(held_vote, observed)[unknown]
    assert log_loss(by_context, held_truth[unknown]) < 0.9 * log_loss(by_table, held_truth[unknown])
    # the same seed fits the same weights
    again = ContextCalibration.fit(vote, truth, local_map, seed=0, voxels=300_000)
    assert again == context


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), batched=st.booleans())
def test_context_calibration_keeps_observed_voxels_and_round_trips(seed, batched):
    from scenesense_explore.predictor.calibration import calibration_from_dict

    rng = np.random.default_rng(seed)
    n, hidden = len(CONTEXT_FEATURES), 4
    cal = ContextCalibration(
        CONTEXT_FEATURES,
        tuple(rng.random(n)),
        tuple(rng.random(n) + 0.1),
        tuple(
            rng.normal(size=s).astype(np.float32)
            for s in [(hidden, n), (hidden, hidden), (1, hidden)]
        ),
        tuple(rng.normal(size=s).astype(np.float32) for s in [(hidden,), (hidden,), (1,)]),
    )
    assert calibration_from_dict(cal.to_dict()) == cal
    shape = (2, 40, 40, 23) if batched else (40, 40, 23)
    vote = rng.integers(0, 5, size=shape).astype(np.float32) / 4
    observed = rng.random(shape) < rng.random()
    vote[observed] = np.round(vote[observed])
    prob = cal.apply(vote, observed)
    np.testing.assert_array_equal(prob[observed], vote[observed])
    assert prob.shape == shape and prob.dtype == np.float32
    assert prob.min() >= 0 and prob.max() <= 1
    if batched:  # a window reads the same alone as in a batch
        np.testing.assert_allclose(cal.apply(vote[1], observed[1]), prob[1], atol=1e-6)


def test_context_features_are_the_planes_at_the_unobserved_voxels():
    vote, _, local_map, _ = context_world(2, n=3)
    observed = local_map != -1
    planes = context_planes(vote, observed, 0.1)
    features = context_features(vote, observed, 0.1)
    assert planes.shape == (len(CONTEXT_FEATURES), *vote.shape)
    assert features.shape == ((~observed).sum(), len(CONTEXT_FEATURES))
    assert features.flags.c_contiguous
    np.testing.assert_array_equal(features, np.moveaxis(planes, 0, -1)[~observed])
    # spot values by hand: the vote itself, the height, the clipped distances
    np.testing.assert_array_equal(planes[CONTEXT_FEATURES.index("vote")], vote)
    height = planes[CONTEXT_FEATURES.index("height")]
    assert height[0, 0, 0, 0] == 0 and height[0, 0, 0, -1] == 1
    distance = planes[CONTEXT_FEATURES.index("distance_observed_m")]
    assert (distance[observed] == 0).all() and distance.max() <= 2.0
    np.testing.assert_allclose(distance[0, 10:, 0, 0], 0.1 * np.arange(1, 31).clip(max=20))


def test_bad_context_calibrations_are_refused():
    from scenesense_explore.predictor.calibration import calibration_from_dict

    vote, truth, local_map, _ = context_world(2, n=2)
    good = ContextCalibration.fit(vote, truth, local_map, seed=0, voxels=20_000).to_dict()
    wide = ContextCalibration.fit(vote, truth, local_map, seed=0, voxels=20_000, hidden=48)
    assert [w.shape for w in wide.weights] == [(48, len(CONTEXT_FEATURES)), (48, 48), (1, 48)]
    assert calibration_from_dict(wide.to_dict()) == wide
    with pytest.raises(ValueError, match="fit it again"):
        calibration_from_dict({**good, "features": good["features"][:-1]})
    with pytest.raises(ValueError, match="does not chain"):
        calibration_from_dict({**good, "weights": good["weights"][::-1]})
    with pytest.raises(ValueError, match="invalid context"):
        calibration_from_dict({"kind": "context", "mean": []})
    with pytest.raises(ValueError, match="finite"):
        bad = [np.full_like(np.asarray(w), np.nan).tolist() for w in good["weights"]]
        calibration_from_dict({**good, "weights": bad})
    with pytest.raises(ValueError, match="no unobserved"):
        ContextCalibration.fit(vote, truth, np.zeros_like(local_map))
    with pytest.raises(ValueError, match="matching windows"):
        ContextCalibration.from_dict(good).apply(np.zeros(4), np.zeros(4, bool))
