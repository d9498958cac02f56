import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenesense_explore.predictor.calibration import VoteCalibration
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


def test_calibrate_checkpoint_stores_the_table_and_the_planner_reads_it(tmp_path):
    import torch

    from scenesense_explore.cli import main
    from scenesense_explore.predictor import Predictor, save_checkpoint, write_shard
    from scenesense_explore.predictor.config import PredictorConfig, UNetConfig
    from scenesense_explore.predictor.model import build_model

    torch.set_num_threads(1)
    config = PredictorConfig(
        name="tiny",
        unet=UNetConfig((8, 16), (False, True), 1, attention_head_dim=8, norm_num_groups=4),
        sampler="ddpm",
        steps=2,
        guidance=1.0,
    )
    ckpt = save_checkpoint(tmp_path / "ck", build_model(config, seed=0), config)
    rng = np.random.default_rng(0)
    gt = rng.random((4, 40, 40, 23)) < 0.3
    local_map = np.where(rng.random(gt.shape) < 0.5, gt.astype(np.int8), -1).astype(np.int8)
    write_shard(tmp_path / "val" / "a.npz", local_map, gt)
    assert Predictor.load(ckpt).calibration is None
    assert main(["calibrate", "--checkpoint", str(ckpt), "--data", str(tmp_path / "val")]) == 0
    predictor = Predictor.load(ckpt)
    cal = predictor.calibration
    assert cal is not None and len(cal.votes) == 5 and sum(cal.voxels) > 0
    assert predictor.metadata["vote_calibration"]["data"] == str(tmp_path / "val")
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
