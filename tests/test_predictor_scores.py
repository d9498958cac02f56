"""Trivial completions, planner-relevant prediction scores and vote calibration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from scenesense_explore.mapping import FREE, OCCUPIED, UNKNOWN
from scenesense_explore.mapping.completion import (
    TRIVIAL_RULES,
    unknown_is_empty,
    unknown_is_occupied,
    walls_continue,
)
from scenesense_explore.predictor.scores import (
    BAND_LAYERS,
    band_errors_by_distance,
    best_trivial,
    calibration,
    called_free,
    distance_bins,
    distance_to_mask,
    distance_to_observed,
    error_rates,
    planner_scores,
    reliability,
    trivial_scores,
)

SHAPE = (12, 12, 23)


@settings(max_examples=40, deadline=None)
@given(arrays(np.int8, SHAPE, elements=st.sampled_from([UNKNOWN, FREE, OCCUPIED])))
def test_every_trivial_rule_keeps_what_was_observed(crop):
    for name, rule in TRIVIAL_RULES.items():
        out = rule(crop)
        assert out.shape == crop.shape and out.dtype == bool, name
        assert out[crop == OCCUPIED].all(), name
        assert not out[crop == FREE].any(), name
        batch = rule(np.stack([crop, crop]))  # batches give the same answer per crop
        np.testing.assert_array_equal(batch[1], out, err_msg=name)
        assert (unknown_is_empty(crop) <= out).all() and (out <= unknown_is_occupied(crop)).all()


def test_walls_continue_up_and_along_their_line_until_free_space():
    crop = np.full(SHAPE, UNKNOWN, np.int8)
    crop[:, :, 1:] = UNKNOWN
    crop[0:4, 5, 14:16] = OCCUPIED  # a wall seen above furniture height, x = 0..3
    crop[9, 5, 14] = FREE  # an opening seen further along the line
    out = walls_continue(crop)
    assert out[0:4, 5, 1:].all()  # the seen wall columns go to floor and top
    assert out[4:9, 5, 1:].all()  # the line continues through unknown columns...
    assert not out[9:, 5, 1:].any()  # ...until the column where free space was seen
    assert out[:, :, 0].all()  # the floor continues under the unknown
    assert not out[:, 7, 1:].any()  # nothing else
    low = np.full(SHAPE, UNKNOWN, np.int8)
    low[0:4, 5, 3:8] = OCCUPIED  # furniture height only: not a wall
    assert not walls_continue(low)[5:, 5, 1:].any()


def test_error_rates_by_hand():
    truth = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0, 0], bool)
    pred = np.array([1, 1, 0, 0, 1, 0, 0, 0, 0, 0], bool)
    mask = np.ones(10, bool)
    rates = error_rates(pred, truth, mask)
    assert rates["false_free"] == pytest.approx(2 / 4)  # two of four obstacles called free
    assert rates["false_occupied"] == pytest.approx(1 / 6)
    assert rates["f1"] == pytest.approx(2 * 2 / (2 * 2 + 1 + 2))
    assert error_rates(pred, truth, np.zeros(10, bool))["false_free"] is None


def test_band_and_column_scores():
    local = np.full((1, *SHAPE), UNKNOWN, np.int8)
    gt = np.zeros((1, *SHAPE), bool)
    gt[0, 2, 2, 5] = True  # an obstacle at 0.4-0.5 m in column (2, 2)
    gt[0, 3, 3, 20] = True  # above the band: does not matter to a ground robot
    local[0, 4, 4, BAND_LAYERS] = OCCUPIED  # a column the map already resolved
    gt[0, 4, 4, BAND_LAYERS] = True
    pred = np.zeros_like(gt)
    pred[0, 2, 2, 9] = True  # the right column, another height in the band
    scores = planner_scores(pred, gt, local)
    assert scores["band"]["false_free"] == pytest.approx(1.0)  # the voxel itself was missed
    assert scores["columns"]["false_free"] == pytest.approx(0.0)  # its column was not
    assert scores["columns"]["occupied"] == 1  # column (4, 4) is resolved: not scored
    assert scores["columns"]["false_occupied"] == pytest.approx(0.0)


def test_distance_to_observed_in_metres():
    local = np.full((2, *SHAPE), UNKNOWN, np.int8)
    local[0, 0, 0, 5] = FREE
    dist = distance_to_observed(local, voxel_size=0.1)
    assert dist[0, 0, 0, 5] == 0.0
    assert dist[0, 3, 4, 5] == pytest.approx(0.5)  # a 3-4-5 triangle of voxels
    assert np.isinf(dist[1]).all()  # nothing observed: everything infinitely far


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    share=st.sampled_from([0.0, 1e-3, 0.02, 0.3, 0.9, 1.0]),
    shape=st.tuples(st.integers(1, 3), st.integers(1, 12), st.integers(1, 12), st.integers(1, 9)),
)
def test_distance_to_mask_is_scipys_exact_transform(seed, share, shape):
    from scipy import ndimage

    mask = np.random.default_rng(seed).random(shape) < share
    dist = distance_to_mask(mask, voxel_size=0.1)
    assert dist.dtype == np.float32 and dist.shape == shape
    for window, got in zip(mask, dist, strict=True):
        if window.any():
            want = (ndimage.distance_transform_edt(~window) * 0.1).astype(np.float32)
            np.testing.assert_array_equal(got, want)
        else:
            assert np.isinf(got).all()


def test_distance_to_mask_wants_a_batch_of_windows():
    with pytest.raises(ValueError, match="N, X, Y, Z"):
        distance_to_mask(np.zeros((40, 40, 23), bool), voxel_size=0.1)


def test_a_bin_edge_belongs_to_the_bin_below_it():
    local = np.full((1, *SHAPE), UNKNOWN, np.int8)
    local[0, 0] = FREE
    bins = distance_bins(local, voxel_size=0.1, edges_m=(0.2, 0.5))
    assert bins[0, 1, 0, 0] == 0 and bins[0, 2, 0, 0] == 0  # 0.1 m and exactly 0.2 m
    assert bins[0, 3, 0, 0] == 1 and bins[0, 5, 0, 0] == 1  # 0.3 m and exactly 0.5 m
    assert bins[0, 6, 0, 0] == 2


def test_band_errors_by_distance_bin_the_unknown_band_voxels():
    local = np.full((1, *SHAPE), UNKNOWN, np.int8)
    local[0, 0, :, :] = FREE  # a seen wall of free space at x = 0
    gt = np.zeros((1, *SHAPE), bool)
    gt[0, 1, :, BAND_LAYERS] = True  # obstacles 0.1 m from it, all found
    gt[0, 8, :, BAND_LAYERS] = True  # obstacles 0.8 m from it, all missed
    pred = np.zeros_like(gt)
    pred[0, 1] = True
    rows = band_errors_by_distance(pred, gt, local, voxel_size=0.1, edges_m=(0.2, 0.5, 1.0))
    assert [(r["from_m"], r["to_m"]) for r in rows] == [
        (0.0, 0.2),
        (0.2, 0.5),
        (0.5, 1.0),
        (1.0, None),
    ]
    assert rows[0]["false_free"] == 0.0 and rows[2]["false_free"] == 1.0
    assert rows[1]["occupied"] == 0 and rows[1]["false_free"] is None
    band_unknown = 11 * 12 * (BAND_LAYERS.stop - BAND_LAYERS.start)
    assert sum(r["occupied"] + r["free"] for r in rows) == band_unknown


def test_calibration_counts_each_vote_level():
    local = np.full((1, *SHAPE), UNKNOWN, np.int8)
    gt = np.zeros((1, *SHAPE), bool)
    vote = np.zeros((1, *SHAPE), np.float32)
    vote[0, :6, :, BAND_LAYERS] = 0.75
    gt[0, :3, :, BAND_LAYERS] = True  # half of the 0.75 voxels are occupied
    cal = calibration(vote, gt, local, k=4)
    assert [c["vote"] for c in cal] == [0.0, 0.25, 0.5, 0.75, 1.0]
    by_vote = {c["vote"]: c for c in cal}
    assert by_vote[0.75]["occupied_share"] == pytest.approx(0.5)
    assert by_vote[0.0]["occupied_share"] == pytest.approx(0.0)
    assert by_vote[0.5]["voxels"] == 0 and by_vote[0.5]["occupied_share"] is None
    band_voxels = 12 * 12 * (BAND_LAYERS.stop - BAND_LAYERS.start)
    assert sum(c["voxels"] for c in cal) == band_voxels


def test_reliability_and_called_free_by_hand():
    local = np.full((1, *SHAPE), UNKNOWN, np.int8)
    local[0, :, :, 0] = FREE  # outside the band: not scored
    gt = np.zeros((1, *SHAPE), bool)
    prob = np.full((1, *SHAPE), 0.5, np.float32)
    gt[0, :6] = True  # the 0.5 voxels: half occupied, so perfectly calibrated
    prob[0, :, :6] = 0.05
    gt[0, :, :6] = False  # ... except where 0.05 meets all-free truth (off by 0.05)
    result = reliability(prob, gt, local)
    half = (12 * 6) / (12 * 12)  # share of voxels at 0.5
    assert gt[0, :, 6:][..., BAND_LAYERS].mean() == pytest.approx(0.5)
    assert result["ece"] == pytest.approx((1 - half) * 0.05)
    assert result["brier"] == pytest.approx(half * 0.25 + (1 - half) * 0.05**2)
    assert [r["from"] for r in result["rows"]] == [0.0, 0.5]
    free = called_free(prob, gt, local, below=0.1)
    assert free["share_called_free"] == pytest.approx(0.5) and free["occupied_share"] == 0.0
    assert called_free(prob, gt, local, below=0.01)["occupied_share"] is None
    with pytest.raises(ValueError, match="no unknown band voxels"):
        reliability(prob, gt, np.zeros_like(local))


def test_trivial_scores_name_the_best_rule():
    rng = np.random.default_rng(0)
    local = rng.choice([UNKNOWN, FREE, OCCUPIED], size=(3, *SHAPE)).astype(np.int8)
    gt = (local == OCCUPIED) | ((local == UNKNOWN) & (rng.random(local.shape) < 0.9))
    scores = trivial_scores(gt, local)
    assert set(scores) == set(TRIVIAL_RULES)
    # truth is nearly all occupied where unknown: calling unknown occupied wins
    assert best_trivial(scores) == "unknown_is_occupied"
    assert scores["unknown_is_empty"]["f1_unobserved"] == pytest.approx(0.0)


def test_train_on_a_folder_without_shards_is_a_clear_error(tmp_path, capsys):
    from scenesense_explore.cli import main

    empty = tmp_path / "empty"
    empty.mkdir()
    args = ["train", "--out", str(tmp_path / "model"), "--steps", "1"]
    assert main([*args, "--data", str(empty)]) == 2
    assert "no .npz shards" in capsys.readouterr().err
    assert main([*args, "--data", str(tmp_path / "missing")]) == 2
    assert "datagen" in capsys.readouterr().err
    (empty / "junk.npz").write_bytes(b"not a shard")
    assert main([*args, "--data", str(empty)]) == 2
    assert "not a readable datagen shard" in capsys.readouterr().err
