"""The default checkpoint ships with the package and loads offline."""

import numpy as np

from scenesense_explore.predictor import Predictor
from scenesense_explore.predictor.predict import DEFAULT_WEIGHTS


def test_shipped_weights_are_small_safetensors_with_a_config():
    files = {p.name: p.stat().st_size for p in DEFAULT_WEIGHTS.iterdir()}
    assert {"config.json", "model.safetensors"} <= set(files)
    assert files["model.safetensors"] < 20 * 2**20
    assert not any(name.endswith((".pt", ".pth", ".pkl", ".bin")) for name in files)


def test_shipped_model_predicts_and_keeps_observations():
    predictor = Predictor.load()
    local_map = np.full((40, 40, 23), -1, np.int8)
    local_map[:, :, 0] = 1
    local_map[10:30, 10:30, 1:15] = 0
    prediction = predictor.predict(local_map, k=2, seed=0)
    assert (prediction.vote[:, :, 0] == 1).all()
    assert (prediction.vote[10:30, 10:30, 1:15] == 0).all()
    assert prediction.samples.shape == (2, 40, 40, 23)


def test_committed_conditional_model_loads_from_float16_and_uses_the_cloud():
    """The ablation model under experiments/ is stored as float16 and runs as float32."""
    from pathlib import Path

    import torch

    folder = Path(__file__).parents[1] / "experiments/results/predictor/conditional/model"
    predictor = Predictor.load(folder)
    assert predictor.conditional and predictor.config.guidance == 3.0
    assert all(p.dtype == torch.float32 for p in predictor.model.parameters())
    local_map = np.full((40, 40, 23), -1, np.int8)
    local_map[:, :, 0] = 1
    rng = np.random.default_rng(0)
    cloud = (rng.random((500, 6)) * [4.0, 4.0, 2.3, 1, 1, 1]).astype(np.float32)
    with_cloud = predictor.predict(local_map, rgbd=cloud, k=2, seed=0)
    without = predictor.predict(local_map, k=2, seed=0)
    assert (with_cloud.vote[:, :, 0] == 1).all() and np.isfinite(with_cloud.vote).all()
    assert not np.array_equal(with_cloud.samples, without.samples)
