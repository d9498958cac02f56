"""Predictor: inpainting invariant, determinism, checkpoints, bad input, training and resume."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safetensors.torch import load_file, save_file

from scenesense_explore.predictor import (
    GRID_SHAPE,
    SAMPLERS,
    CheckpointError,
    PointEncoderConfig,
    Predictor,
    PredictorConfig,
    UNetConfig,
    build_model,
    evaluate_predictor,
    load_checkpoint,
    preset,
    save_checkpoint,
    train,
    write_shard,
)
from scenesense_explore.predictor.data import augment, load_shards
from scenesense_explore.predictor.metrics_eval import (
    fid_kid,
    grid_scores,
    mmd,
    occupancy_scores,
    vp_over_vo,
)
from scenesense_explore.predictor.model import from_model_layout, to_model_layout
from scenesense_explore.predictor.report import run_ablation
from scenesense_explore.predictor.sampling import sample_occupancy, training_scheduler
from scenesense_explore.predictor.training import latest_checkpoint

TINY_UNET = UNetConfig(
    (8, 16), (False, True), layers_per_block=1, attention_head_dim=8, norm_num_groups=4
)
TINY = PredictorConfig(
    name="tiny", unet=TINY_UNET, sampler="ddpm", steps=3, guidance=1.0, noise_skip=True
)
TINY_COND = PredictorConfig(
    name="tiny-cond",
    unet=TINY_UNET,
    cross_attention_dim=8,
    sampler="ddpm",
    steps=3,
    encoder=PointEncoderConfig(
        num_points=64, centroids=(16, 4), neighbours=(8, 4), mlps=((8,), (8,)), sampling="fps"
    ),
)
TINY_MAP = replace(TINY, name="tiny-map", map_input=True)
SCALE = np.array([4.0, 4.0, 2.3, 1.0, 1.0, 1.0], np.float32)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny nets gain nothing from threads, and busy-waiting threads crawl on a shared CPU."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def tiny() -> Predictor:
    return Predictor.from_config(TINY, seed=0, device="cpu")


@pytest.fixture(scope="module")
def tiny_cond() -> Predictor:
    return Predictor.from_config(TINY_COND, seed=0, device="cpu")


@pytest.fixture(scope="module")
def tiny_map() -> Predictor:
    return Predictor.from_config(TINY_MAP, seed=0, device="cpu")


def random_map(seed: int, p_unknown: float = 0.6) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = [p_unknown, (1 - p_unknown) * 0.7, (1 - p_unknown) * 0.3]
    return rng.choice(np.array([-1, 0, 1], np.int8), size=GRID_SHAPE, p=p)


def random_cloud(seed: int, n: int = 100) -> np.ndarray:
    return (np.random.default_rng(seed).random((n, 6)) * SCALE).astype(np.float32)


def assert_honours(local_map: np.ndarray, vote: np.ndarray, samples: np.ndarray) -> None:
    occ, free = local_map == 1, local_map == 0
    assert samples[..., occ].all() and not samples[..., free].any()
    assert (vote[occ] == 1).all() and (vote[free] == 0).all()


@pytest.mark.parametrize("sampler", SAMPLERS)
@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 2**16),
    p_unknown=st.floats(0.0, 1.0),
    model=st.sampled_from(["plain", "points", "map"]),
)
def test_output_equals_observation_on_observed_voxels(
    tiny, tiny_cond, tiny_map, sampler, seed, p_unknown, model
):
    local_map = random_map(seed, p_unknown)
    predictor, rgbd = {
        "plain": (tiny, None),
        "points": (tiny_cond, random_cloud(seed)),
        "map": (tiny_map, None),
    }[model]
    out = predictor.predict(
        local_map, rgbd=rgbd, k=2, steps=2, sampler=sampler, seed=seed, guidance=3.0
    )
    assert out.vote.dtype == np.float32 and out.vote.shape == GRID_SHAPE
    assert out.samples.dtype == bool and out.samples.shape == (2, *GRID_SHAPE)
    assert out.vote.min() >= 0 and out.vote.max() <= 1
    np.testing.assert_array_equal(out.vote, out.samples.mean(axis=0))
    assert_honours(local_map, out.vote, out.samples)


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_every_sampler_at_its_default_steps(tiny, sampler):
    local_map = random_map(1)
    out = tiny.predict(local_map, k=1, sampler=sampler, seed=0)
    assert_honours(local_map, out.vote, out.samples)


def test_batch_of_maps_with_some_clouds(tiny_cond):
    maps = np.stack([random_map(1), random_map(2, 0.2), random_map(3, 1.0)])
    clouds = [random_cloud(1), None, np.zeros((0, 6), np.float32)]
    out = tiny_cond.predict(maps, rgbd=clouds, k=3, seed=4)
    assert out.vote.shape == (3, *GRID_SHAPE) and out.samples.shape == (3, 3, *GRID_SHAPE)
    for i in range(3):
        assert_honours(maps[i], out.vote[i], out.samples[i])


def test_same_seed_same_output_and_seeds_differ(tiny, tiny_cond):
    local_map = random_map(5)
    a = tiny.predict(local_map, k=2, seed=11)
    b = tiny.predict(local_map, k=2, seed=11)
    c = tiny.predict(local_map, k=2, seed=12)
    np.testing.assert_array_equal(a.samples, b.samples)
    assert (a.samples != c.samples).any()
    cloud = random_cloud(5)
    d = tiny_cond.predict(local_map, rgbd=cloud, k=2, seed=3, sampler="dpmsolver++")
    e = tiny_cond.predict(local_map, rgbd=cloud, k=2, seed=3, sampler="dpmsolver++")
    np.testing.assert_array_equal(d.samples, e.samples)


class TwoGridOracle(torch.nn.Module):
    """The exact noise predictor of a data set holding just two grids, equally likely."""

    config = TINY

    def __init__(self, grids: torch.Tensor) -> None:
        super().__init__()
        self.grids = grids  # (2, 23, 40, 40) in {-1, 1}
        self.alpha_bar = training_scheduler(TINY.schedule).alphas_cumprod

    def forward(self, x, t, tokens=None, map_channels=None):
        a, s = self.alpha_bar[t].sqrt(), (1 - self.alpha_bar[t]).sqrt()
        d2 = ((x[:, None] - a * self.grids[None]) ** 2).flatten(2).sum(-1)
        w = torch.softmax(-d2 / (2 * s * s), dim=1)
        x0 = torch.einsum("bi,ichw->bchw", w, self.grids)
        return (x - a * x0) / s


@pytest.mark.parametrize(("sampler", "steps"), [("ddpm", 30), ("ddim", 10), ("dpmsolver++", 6)])
def test_inpainting_with_the_exact_denoiser_completes_the_observed_grid(sampler, steps):
    # two rooms with a floor; a wall at x = 10 in room A, at x = 30 in room B
    rooms = np.zeros((2, *GRID_SHAPE), bool)
    rooms[:, :, :, 0] = True
    rooms[0, 10:12, :, :20] = True
    rooms[1, 30:32, :, :20] = True
    grids = torch.from_numpy(to_model_layout(rooms).astype(np.float32) * 2 - 1)
    oracle = TwoGridOracle(grids)
    for seen in (0, 1):  # observe x < 20 of one room: the other half must be completed from it
        local_map = np.full(GRID_SHAPE, -1, np.int8)
        local_map[:20] = rooms[seen, :20]
        observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(local_map)))[None]
        generator = torch.Generator().manual_seed(seen)
        x = sample_occupancy(
            oracle, observed.repeat(2, 1, 1, 1), sampler=sampler, steps=steps, generator=generator
        )
        completed = from_model_layout((x > 0).numpy())
        assert (completed == rooms[seen]).all()


def test_inpaint_off_ignores_the_observation(tiny):
    local_map = np.ones(GRID_SHAPE, np.int8)
    out = tiny.predict(local_map, k=1, seed=0, inpaint=False)
    assert not out.samples.all()  # an untrained net does not reproduce an all-occupied map


def test_layout_round_trip():
    grid = np.arange(np.prod(GRID_SHAPE)).reshape(GRID_SHAPE)
    chw = to_model_layout(grid)
    assert chw.shape == (23, 40, 40) and chw[5, 3, 7] == grid[3, 7, 5]
    np.testing.assert_array_equal(from_model_layout(chw), grid)


def test_save_load_round_trip_gives_identical_predictions(tmp_path, tiny_cond):
    path = save_checkpoint(tmp_path / "ck", tiny_cond.model, TINY_COND, {"note": "test"})
    loaded = Predictor.load(path, device="cpu")
    assert loaded.config == TINY_COND and loaded.metadata == {"note": "test"}
    local_map, cloud = random_map(8), random_cloud(8)
    a = tiny_cond.predict(local_map, rgbd=cloud, k=2, seed=1)
    b = loaded.predict(local_map, rgbd=cloud, k=2, seed=1)
    np.testing.assert_array_equal(a.samples, b.samples)


def test_bad_checkpoints_raise_checkpoint_error(tmp_path, tiny):
    good = save_checkpoint(tmp_path / "good", tiny.model, TINY)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "absent")
    # weights of another shape than the config describes
    wrong = save_checkpoint(tmp_path / "wrong", build_model(TINY), TINY)
    header = json.loads((wrong / "config.json").read_text())
    header["config"]["unet"]["block_out_channels"] = [8, 32]
    (wrong / "config.json").write_text(json.dumps(header))
    with pytest.raises(CheckpointError, match="wrong shape"):
        load_checkpoint(wrong)
    # a missing tensor
    state = load_file(str(good / "model.safetensors"))
    state.pop(sorted(state)[0])
    save_file(state, str(tmp_path / "missing.safetensors"))
    (tmp_path / "missing").mkdir()
    (tmp_path / "missing" / "config.json").write_text((good / "config.json").read_text())
    (tmp_path / "missing.safetensors").rename(tmp_path / "missing" / "model.safetensors")
    with pytest.raises(CheckpointError, match="missing"):
        load_checkpoint(tmp_path / "missing")
    # corrupt and truncated weights, corrupt config
    weights = good / "model.safetensors"
    data = weights.read_bytes()
    weights.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(CheckpointError, match="safetensors"):
        load_checkpoint(good)
    weights.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="safetensors"):
        load_checkpoint(good)
    (good / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="JSON"):
        load_checkpoint(good)
    (wrong / "model.safetensors").unlink()
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(wrong)


def test_missing_default_weights_say_how_to_train(monkeypatch, tmp_path):
    monkeypatch.setattr("scenesense_explore.predictor.predict.DEFAULT_WEIGHTS", tmp_path / "w")
    with pytest.raises(FileNotFoundError, match="train"):
        Predictor.load()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"local_map": np.zeros((40, 40, 22), np.int8)}, "shape"),
        ({"local_map": np.zeros((2, 3, 40, 40, 23), np.int8)}, "shape"),
        ({"local_map": np.zeros(GRID_SHAPE, np.float32)}, "int8"),
        ({"local_map": np.full(GRID_SHAPE, 2, np.int8)}, "-1, 0 or 1"),
        ({"local_map": [[0]]}, "numpy"),
        ({"k": 0}, "k must"),
        ({"k": 2.5}, "k must"),
        ({"sampler": "euler"}, "unknown sampler"),
        ({"steps": 0}, "steps"),
        ({"guidance": float("nan")}, "guidance"),
        ({"rgbd": np.full((10, 6), np.nan, np.float32)}, "NaN"),
        ({"rgbd": np.zeros((10, 3), np.float32)}, r"\(P, 6\)"),
    ],
)
def test_bad_inputs_raise_value_error(tiny_cond, kwargs, match):
    args = {"local_map": random_map(0), **kwargs}
    with pytest.raises(ValueError, match=match):
        tiny_cond.predict(**args)


def test_unconditional_model_rejects_rgbd(tiny):
    with pytest.raises(ValueError, match="unconditional"):
        tiny.predict(random_map(0), rgbd=random_cloud(0))


def test_map_input_model_reads_the_observation(tiny_map):
    """The observed map reaches the net: two maps that differ only in what is observed give
    different noise estimates, and the model refuses to run without the map."""
    x = torch.zeros(1, GRID_SHAPE[2], *GRID_SHAPE[:2])
    t = torch.tensor([500])
    seen = torch.from_numpy(to_model_layout(random_map(0, 0.3))[None])
    unseen = torch.full_like(seen, -1)
    with torch.no_grad():
        a = tiny_map.model(x, t, map_channels=tiny_map.model.map_channels(seen))
        b = tiny_map.model(x, t, map_channels=tiny_map.model.map_channels(unseen))
    assert a.shape == x.shape and not torch.allclose(a, b)
    with pytest.raises(ValueError, match="observed map"):
        tiny_map.model(x, t)
    assert TINY_MAP.in_channels == 3 * GRID_SHAPE[2] and TINY.in_channels == GRID_SHAPE[2]
    assert PredictorConfig.from_dict(TINY_MAP.to_dict()) == TINY_MAP


def test_training_batches_keep_map_and_truth_aligned(tmp_path):
    """Each sample's map gets the same flip and rotation as its ground truth."""
    from scenesense_explore.predictor.training import make_batch

    _synthetic_shards(tmp_path / "data", with_points=False)
    data = load_shards(tmp_path / "data", with_maps=True)
    rng = np.random.default_rng(0)
    for _ in range(5):
        batch = make_batch(data, TINY_MAP, 6, rng, torch.device("cpu"), with_maps=True)
        assert batch.observed is not None and batch.observed.shape == batch.x0.shape
        assert (batch.x0[batch.observed == 1] == 1).all()
        assert (batch.x0[batch.observed == 0] == -1).all()
        assert (batch.observed == -1).any()


def test_map_input_checkpoint_of_the_wrong_width_is_refused(tmp_path, tiny, tiny_map):
    good = save_checkpoint(tmp_path / "map", tiny_map.model, TINY_MAP)
    assert Predictor.load(good).config.map_input
    config = json.loads((good / "config.json").read_text())
    config["config"]["map_input"] = False  # the weights no longer fit the config
    (good / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError):
        Predictor.load(good)


def test_presets_validate_and_build():
    lean, paper = preset("lean"), preset("paper")
    assert not lean.conditional and lean.sampler == "dpmsolver++"
    assert paper.conditional and paper.sampler == "ddpm" and paper.steps == 30
    assert paper.unet.block_out_channels == (128, 256, 512, 512)
    assert paper.cross_attention_dim == 128 and paper.encoder.num_tokens == 2048
    assert preset("lean", conditioning=True).conditional
    lean_map = preset("lean-map")
    assert lean_map.map_input and not lean.map_input and lean_map.unet == lean.unet
    assert PredictorConfig.from_dict(json.loads(json.dumps(paper.to_dict()))) == paper
    params = sum(p.numel() for p in build_model(lean).parameters())
    assert 2e6 < params < 4e6
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")


def _synthetic_shards(directory, n=24, with_points=True):
    """Rooms with a floor slab and one wall; the map has seen a random half of it."""
    rng = np.random.default_rng(0)
    gt = np.zeros((n, *GRID_SHAPE), bool)
    gt[..., 0] = True
    for i in range(n):
        x = rng.integers(5, 35)
        gt[i, x : x + 2, :, :20] = True
    seen = rng.random(gt.shape) < 0.5
    local_map = np.where(seen, gt.astype(np.int8), -1).astype(np.int8)
    points = (rng.random((n, 80, 6)) * SCALE).astype(np.float32) if with_points else None
    half = n // 2
    write_shard(
        directory / "shard_000.npz",
        local_map[:half],
        gt[:half],
        None if points is None else points[:half],
    )
    write_shard(
        directory / "shard_001.npz",
        local_map[half:],
        gt[half:],
        None if points is None else points[half:],
    )
    return local_map, gt


def test_tiny_training_lowers_the_loss_and_loads(tmp_path):
    _synthetic_shards(tmp_path / "data", with_points=False)
    result = train(
        tmp_path / "data",
        TINY,
        tmp_path / "run",
        steps=30,
        batch_size=4,
        lr=3e-3,
        warmup=3,
        log_every=10,
        checkpoint_every=30,
        progress=False,
    )
    assert result.start_step == 0 and len(result.losses) == 30
    assert np.mean(result.losses[-5:]) < 0.95 * np.mean(result.losses[:5])
    log = (tmp_path / "run" / "loss_log.csv").read_text().splitlines()
    assert log[0] == "step,loss,lr,elapsed_s" and [r.split(",")[0] for r in log[1:]] == [
        "10",
        "20",
        "30",
    ]
    predictor = Predictor.load(result.model_dir)
    assert predictor.metadata["steps"] == 30 and "final_loss" in predictor.metadata
    local_map = random_map(3)
    out = predictor.predict(local_map, k=2, seed=0)
    assert_honours(local_map, out.vote, out.samples)


def test_resume_continues_from_the_saved_step_exactly(tmp_path):
    _synthetic_shards(tmp_path / "data")
    kw = dict(
        steps=8, batch_size=3, lr=2e-3, warmup=2, log_every=2, checkpoint_every=4, progress=False
    )
    straight = train(tmp_path / "data", TINY_COND, tmp_path / "a", **kw)
    # the same run interrupted after its step-4 checkpoint
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(tmp_path / "b" / "checkpoints" / "step_00000008")
    shutil.rmtree(tmp_path / "b" / "model")
    assert latest_checkpoint(tmp_path / "b").name == "step_00000004"
    resumed = train(tmp_path / "data", TINY_COND, tmp_path / "b", **kw)
    assert resumed.start_step == 4 and resumed.losses == straight.losses[4:]
    a = load_file(str(straight.model_dir / "model.safetensors"))
    b = load_file(str(resumed.model_dir / "model.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    rows = [r.split(",")[0] for r in (tmp_path / "b" / "loss_log.csv").read_text().splitlines()]
    assert rows == ["step", "2", "4", "6", "8"]
    # a different config cannot resume this run
    with pytest.raises(CheckpointError, match="differs"):
        train(tmp_path / "data", TINY, tmp_path / "b", **kw)


def test_map_input_training_weights_unknown_voxels_and_resumes(tmp_path):
    _synthetic_shards(tmp_path / "data", with_points=False)
    kw = dict(
        steps=6,
        batch_size=3,
        lr=2e-3,
        warmup=2,
        log_every=2,
        checkpoint_every=3,
        progress=False,
        known_weight=0.1,
    )
    straight = train(tmp_path / "data", TINY_MAP, tmp_path / "a", **kw)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(tmp_path / "b" / "checkpoints" / "step_00000006")
    resumed = train(tmp_path / "data", TINY_MAP, tmp_path / "b", **kw)
    assert resumed.start_step == 3 and resumed.losses == straight.losses[3:]
    plain = train(tmp_path / "data", TINY_MAP, tmp_path / "c", **{**kw, "known_weight": 1.0})
    assert plain.losses != straight.losses  # the weighting changes the objective
    banded = train(tmp_path / "data", TINY_MAP, tmp_path / "e", **{**kw, "band_weight": 3.0})
    assert banded.losses != straight.losses
    assert Predictor.load(banded.model_dir).metadata["band_weight"] == 3.0
    loaded = Predictor.load(straight.model_dir)
    assert loaded.config.map_input and loaded.metadata["known_weight"] == 0.1
    assert loaded.metadata["band_weight"] == 1.0
    local_map = random_map(5)
    out = loaded.predict(local_map, k=2, seed=0)
    assert_honours(local_map, out.vote, out.samples)
    with pytest.raises(ValueError, match="known_weight"):
        train(tmp_path / "data", TINY_MAP, tmp_path / "d", **{**kw, "known_weight": 2.0})
    for bad in (0.0, float("nan")):
        with pytest.raises(ValueError, match="band_weight"):
            train(tmp_path / "data", TINY_MAP, tmp_path / "d", **{**kw, "band_weight": bad})


def test_bfloat16_training_resumes_exactly_and_init_from_starts_from_weights(tmp_path):
    _synthetic_shards(tmp_path / "data", with_points=False)
    kw = dict(
        steps=6, batch_size=3, lr=2e-3, warmup=2, log_every=2, checkpoint_every=3, progress=False
    )
    bf16 = train(tmp_path / "data", TINY_MAP, tmp_path / "a", precision="bfloat16", **kw)
    fp32 = train(tmp_path / "data", TINY_MAP, tmp_path / "f", **kw)
    assert bf16.losses != fp32.losses and np.allclose(bf16.losses, fp32.losses, rtol=0.1)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(tmp_path / "b" / "checkpoints" / "step_00000006")
    resumed = train(tmp_path / "data", TINY_MAP, tmp_path / "b", precision="bfloat16", **kw)
    assert resumed.start_step == 3 and resumed.losses == bf16.losses[3:]
    assert Predictor.load(bf16.model_dir).metadata["precision"] == "bfloat16"
    # a second schedule that starts from the first run's weights
    longer = train(tmp_path / "data", TINY_MAP, tmp_path / "c", init_from=bf16.model_dir, **kw)
    assert longer.losses[0] < fp32.losses[0]  # it starts where the trained weights are
    assert Predictor.load(longer.model_dir).metadata["init_from"] == str(bf16.model_dir)
    with pytest.raises(CheckpointError, match="vs config"):  # weights of another shape
        train(tmp_path / "data", TINY, tmp_path / "d", init_from=bf16.model_dir, **kw)
    with pytest.raises(ValueError, match="precision"):
        train(tmp_path / "data", TINY_MAP, tmp_path / "e", precision="float16", **kw)


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_bfloat16_prediction_keeps_observed_space_and_is_close_to_float32(seed):
    predictor = Predictor.from_config(TINY_MAP, seed=0, device="cpu")
    local_map = random_map(seed)
    full = predictor.predict(local_map, k=3, seed=seed)
    half = predictor.predict(local_map, k=3, seed=seed, precision="bfloat16")
    assert_honours(local_map, half.vote, half.samples)
    # the same noise: most voxels come out the same
    assert (full.samples == half.samples).mean() > 0.9
    with pytest.raises(ValueError, match="precision"):
        predictor.predict(local_map, k=1, precision="half")


def test_bfloat16_denoiser_is_a_cached_cast_copy_matching_autocast():
    predictor = Predictor.from_config(TINY_MAP, seed=0, device="cpu")
    assert predictor.denoiser("float32") is predictor.model
    half = predictor.denoiser("bfloat16")
    assert half is predictor.denoiser("bfloat16") and half is not predictor.model
    assert all(p.dtype == torch.bfloat16 for p in half.parameters())
    assert all(p.dtype == torch.float32 for p in predictor.model.parameters())
    observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(random_map(3))))[None]
    kw = dict(sampler="dpmsolver++", steps=4)
    cast = sample_occupancy(half, observed, generator=torch.Generator().manual_seed(0), **kw)
    amp = sample_occupancy(
        predictor.model,
        observed,
        generator=torch.Generator().manual_seed(0),
        precision="bfloat16",
        **kw,
    )
    assert cast.dtype == torch.float32 and ((cast > 0) == (amp > 0)).float().mean() > 0.9
    with pytest.raises(ValueError, match="weights are bfloat16"):
        sample_occupancy(half, observed, generator=torch.Generator(), precision="float32", **kw)
    with pytest.raises(ValueError, match="precision"):
        predictor.denoiser("float16")


@pytest.mark.slow
@pytest.mark.parametrize("config", [TINY_MAP, TINY_COND], ids=["map-input", "conditional"])
def test_frozen_denoiser_matches_the_eager_copy_and_keeps_a_graph_per_shape(config):
    from scenesense_explore.predictor.frozen import MAX_GRAPHS, FrozenDenoiser

    predictor = Predictor.from_config(config, seed=0, device="cpu")
    frozen = predictor.denoiser("bfloat16")
    assert isinstance(frozen, FrozenDenoiser) and frozen.graphs == 0
    eager = frozen.denoiser
    gen = torch.Generator().manual_seed(0)

    def inputs(batch: int) -> tuple:
        x = torch.randn(batch, 23, 40, 40, generator=gen).to(torch.bfloat16)
        tokens = None
        if config.conditional:
            tokens = torch.randn(batch, 3, config.cross_attention_dim, generator=gen)
            tokens = tokens.to(torch.bfloat16)
        maps = None
        if config.map_input:
            observed = torch.from_numpy(to_model_layout(random_map(batch)).copy())[None]
            maps = eager.map_channels(observed.repeat(batch, 1, 1, 1)).to(torch.bfloat16)
        return x, torch.tensor(700), tokens, maps

    with torch.inference_mode():
        for batch in (2, 2, 3):
            x, t, tokens, maps = inputs(batch)
            got = frozen(x, t, tokens, map_channels=maps).float()
            want = eager(x, t, tokens, map_channels=maps).float()
            assert got.shape == want.shape
            assert torch.allclose(got, want, atol=0.05, rtol=0.05)
        assert frozen.graphs == 2  # batches 2 and 3; the second 2 reused its graph
        for batch in range(4, 5 + MAX_GRAPHS):
            x, t, tokens, maps = inputs(batch)
            frozen(x, t, tokens, map_channels=maps)
        assert frozen.graphs == MAX_GRAPHS


def test_predictions_through_frozen_graphs_are_deterministic_and_honour_observations():
    predictor = Predictor.from_config(replace(TINY_MAP, precision="bfloat16"), device="cpu")
    local_map = random_map(5)
    first = predictor.predict(local_map, k=3, seed=4)
    assert_honours(local_map, first.vote, first.samples)
    again = predictor.predict(local_map, k=3, seed=4)
    assert (first.samples == again.samples).all()
    eager = Predictor.from_config(replace(TINY_MAP, precision="bfloat16"), device="cpu")
    eager._denoisers["bfloat16"] = eager.denoiser("bfloat16").denoiser  # the unfrozen copy
    same_noise = eager.predict(local_map, k=3, seed=4)
    assert (first.samples == same_noise.samples).mean() > 0.95


def test_inference_defaults_change_after_training_but_not_the_architecture(tmp_path):
    from scenesense_explore.predictor.checkpoint import set_inference_defaults

    model = build_model(TINY_MAP, seed=0)
    save_checkpoint(tmp_path / "ckpt", model, TINY_MAP, {"note": "kept"})
    new = set_inference_defaults(tmp_path / "ckpt", steps=2, precision="bfloat16")
    loaded = Predictor.load(tmp_path / "ckpt")
    assert loaded.config == new and (new.steps, new.precision) == (2, "bfloat16")
    assert loaded.metadata == {"note": "kept"}
    with pytest.raises(ValueError, match="only"):
        set_inference_defaults(tmp_path / "ckpt", map_input=False)
    with pytest.raises(ValueError, match="precision"):
        set_inference_defaults(tmp_path / "ckpt", precision="int8")
    assert Predictor.load(tmp_path / "ckpt").config == new  # a refused change writes nothing


def test_samples_per_vote_is_a_checkpoint_default(tmp_path):
    """K comes from the checkpoint unless a call names it; a config written before the field
    existed reads as K = 4; K = 0 is refused before anything is written."""
    from scenesense_explore.predictor.checkpoint import CONFIG_FILE, set_inference_defaults

    model = build_model(TINY_MAP, seed=0)
    save_checkpoint(tmp_path / "ckpt", model, TINY_MAP, {})
    path = tmp_path / "ckpt" / CONFIG_FILE
    header = json.loads(path.read_text())
    del header["config"]["samples"]
    path.write_text(json.dumps(header))
    assert Predictor.load(tmp_path / "ckpt").config.samples == 4
    set_inference_defaults(tmp_path / "ckpt", samples=3, steps=2)
    predictor = Predictor.load(tmp_path / "ckpt")
    assert predictor.predict(random_map(0), seed=0).samples.shape[0] == 3
    assert predictor.predict(random_map(0), k=2, seed=0).samples.shape[0] == 2
    with pytest.raises(ValueError, match="samples"):
        set_inference_defaults(tmp_path / "ckpt", samples=0)
    assert Predictor.load(tmp_path / "ckpt").config.samples == 3


@pytest.mark.parametrize("band_weight", [1.0, 3.0])
def test_weighted_loss_ignores_known_voxels_at_zero_weight(band_weight):
    """With weight 0 on observed voxels, the loss is the MSE over the unknown ones, the band's
    voxels counted ``band_weight`` times."""
    from scenesense_explore.predictor.scores import BAND_LAYERS
    from scenesense_explore.predictor.training import diffusion_loss

    model = build_model(TINY_MAP, seed=0)
    noise_scheduler = training_scheduler(TINY_MAP.schedule)
    x0 = torch.from_numpy(to_model_layout(random_map(1) == 1)[None].astype(np.float32)) * 2 - 1
    observed = torch.from_numpy(to_model_layout(random_map(2))[None])
    weighted = diffusion_loss(
        model,
        noise_scheduler,
        x0,
        torch.Generator().manual_seed(0),
        None,
        observed,
        0.0,
        band_weight,
    )
    gen = torch.Generator().manual_seed(0)
    noise = torch.randn(x0.shape, generator=gen)
    t = torch.randint(0, 1000, (1,), generator=gen)
    with torch.no_grad():
        est = model(
            noise_scheduler.add_noise(x0, noise, t), t, map_channels=model.map_channels(observed)
        )
    unknown = (observed < 0).float()
    unknown[:, BAND_LAYERS] *= band_weight
    expected = ((est - noise).square() * unknown).sum() / unknown.sum()
    assert torch.allclose(weighted.detach(), expected, rtol=1e-5)


def test_shards_with_no_samples_say_so(tmp_path):
    empty = np.zeros((0, *GRID_SHAPE))
    write_shard(tmp_path / "empty.npz", empty.astype(np.int8), empty.astype(bool))
    with pytest.raises(ValueError, match="hold no samples"):
        load_shards(tmp_path, with_maps=True)


def test_loaded_running_maps_match_the_shards(tmp_path):
    local_map, _ = _synthetic_shards(tmp_path / "data", n=6, with_points=False)
    data = load_shards(tmp_path / "data", with_maps=True)
    np.testing.assert_array_equal(data.local_maps(np.arange(6)), local_map)
    with pytest.raises(ValueError, match="without its running maps"):
        load_shards(tmp_path / "data").local_maps(np.arange(2))


def test_bad_shards_name_the_file(tmp_path):
    np.savez(
        tmp_path / "bad.npz",
        local_map=np.zeros((2, 40, 40, 23), np.int8),
        gt=np.zeros((2, 40, 40, 22), bool),
    )
    with pytest.raises(ValueError, match=r"bad\.npz"):
        load_shards(tmp_path)
    with pytest.raises(FileNotFoundError):
        load_shards(tmp_path / "empty")


@settings(max_examples=20, deadline=None)
@given(rotation=st.integers(0, 3), flip=st.booleans(), seed=st.integers(0, 1000))
def test_augmentation_moves_points_with_the_grid(rotation, flip, seed):
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, 40, size=(30, 2))
    points = np.zeros((30, 6), np.float32)
    points[:, :2] = (idx + rng.uniform(0.1, 0.9, size=idx.shape)) * 0.1  # inside the voxel
    grid = np.zeros(GRID_SHAPE, bool)
    grid[idx[:, 0], idx[:, 1], 0] = True
    new_grid, new_points = augment(grid, points, rotation, flip)
    cells = np.floor(new_points[:, :2] / 0.1).astype(int)
    assert new_grid[cells[:, 0], cells[:, 1], 0].all()
    assert new_grid.sum() == grid.sum()


def test_metrics():
    gt = np.zeros((2, *GRID_SHAPE), bool)
    gt[:, :10] = True
    pred = gt.copy()
    pred[:, 10:15] = True  # 5 slabs of false positives
    s = occupancy_scores(pred, gt)
    assert s["recall"] == 1.0 and s["precision"] == pytest.approx(10 / 15)
    assert s["iou"] == pytest.approx(10 / 15) and s["f1"] == pytest.approx(0.8)
    assert occupancy_scores(np.zeros(3, bool), np.zeros(3, bool))["f1"] == 1.0
    local_map = np.full(gt.shape, -1, np.int8)
    local_map[:, :5] = 1
    g = grid_scores(local_map == 1, gt, local_map)
    assert g["recall"] == pytest.approx(0.5) and g["recall_unobserved"] == 0.0
    np.testing.assert_allclose(vp_over_vo(pred, local_map), 3.0)
    rng = np.random.default_rng(0)
    a, b = rng.random((6, *GRID_SHAPE)) < 0.2, rng.random((6, *GRID_SHAPE)) < 0.2
    assert abs(mmd(a, b)) < mmd(a, np.zeros_like(b))
    status = fid_kid(a, b)
    assert "available" in status and (status["available"] or status["reason"])


def test_evaluate_predictor_reports_model_and_running_map(tmp_path, tiny):
    _synthetic_shards(tmp_path / "data", n=6, with_points=False)
    report = evaluate_predictor(tiny, tmp_path / "data", k=2, steps=2, batch_size=4, progress=False)
    assert report["n_frames"] == 6 and report["settings"]["rgbd"] is False
    for who in ("model", "running_map"):
        for key in ("f1", "iou_unobserved", "f1_unobserved", "mmd"):
            assert isinstance(report[who][key], float)
    assert report["running_map"]["precision"] == 1.0  # the map only claims what it saw
    json.dumps(report)


def test_evaluate_predictor_can_threshold_the_calibrated_probability(tmp_path, tiny):
    from scenesense_explore.predictor.calibration import VoteCalibration

    _synthetic_shards(tmp_path / "data", n=4, with_points=False)
    args = dict(k=2, steps=2, batch_size=4, progress=False)
    with pytest.raises(ValueError, match="calibrate"):
        evaluate_predictor(tiny, tmp_path / "data", calibrated=True, **args)
    try:  # a calibration that calls every unknown voxel free
        tiny.calibration = VoteCalibration((0.0, 1.0), (0.0, 0.0))
        report = evaluate_predictor(tiny, tmp_path / "data", calibrated=True, **args)
        raw = evaluate_predictor(tiny, tmp_path / "data", **args)
    finally:
        tiny.calibration = None
    assert report["settings"]["calibrated"] is True
    assert report["model"]["recall_unobserved"] == 0.0
    assert raw["model"]["recall_unobserved"] > 0.0


@pytest.mark.slow
def test_ablation_covers_the_papers_three_ablations(tmp_path, tiny, tiny_cond):
    _synthetic_shards(tmp_path / "data", n=4)
    table = run_ablation(
        tiny_cond, tmp_path / "data", tmp_path / "out", max_samples=2, unconditional=tiny
    )
    summary = json.loads((tmp_path / "out" / "ablation.json").read_text())
    settings_of = {}
    for row in summary["rows"]:
        settings_of.setdefault(row["ablation"], []).append(row["setting"])
        assert 0.0 <= row["f1"] <= 1.0 and row["seconds_per_map"] > 0
    assert settings_of == {
        "steps": ["2", "3", "4", "10", "20"],
        "guidance": ["0.0", "1.0", "3.0", "5.0"],
        "conditioning": ["rgbd", "no rgbd", "uncond net"],
        "inpainting": ["on", "off"],
    }
    assert "uncond net" in table and "tiny" in summary["note"]
    assert (tmp_path / "out" / "ablation.png").stat().st_size > 0
    csv_rows = (tmp_path / "out" / "ablation.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + len(summary["rows"])
    # an unconditional model has no guidance or conditioning to ablate, and says so
    run_ablation(tiny, tmp_path / "data", tmp_path / "plain", max_samples=2)
    plain = json.loads((tmp_path / "plain" / "ablation.json").read_text())
    assert {r["ablation"] for r in plain["rows"]} == {"steps", "inpainting"}
    assert "unconditional" in plain["note"]
    with pytest.raises(FileNotFoundError, match=r"no \.npz shards"):
        run_ablation(tiny, tmp_path / "nothing", tmp_path / "x")


def test_fid_kid_feeds_clean_fid_every_height_slice(tmp_path, monkeypatch):
    """With clean-fid and its weights present (faked here: they cannot be downloaded on this
    machine), every height slice of every grid goes to clean-fid as a 40 x 40 grey image."""
    import sys
    import types

    from PIL import Image

    from scenesense_explore.predictor import metrics_eval

    seen = {}

    def compute(kind):
        def run(folder_a, folder_b, **kwargs):
            for name, folder in (("pred", folder_a), ("gt", folder_b)):
                files = sorted(Path(folder).iterdir())
                seen[name] = [np.asarray(Image.open(f)) for f in files]
                seen[name + "_names"] = [f.name for f in files]
            seen[kind] = kwargs
            return 0.25

        return run

    fake = types.ModuleType("cleanfid")
    fake.fid = types.SimpleNamespace(compute_fid=compute("fid"), compute_kid=compute("kid"))
    monkeypatch.setitem(sys.modules, "cleanfid", fake)
    weights = tmp_path / "inception.pt"
    weights.write_bytes(b"stand-in")
    monkeypatch.setattr(metrics_eval, "CLEANFID_WEIGHTS", weights)
    rng = np.random.default_rng(0)
    pred, gt = rng.random((2, *GRID_SHAPE)) < 0.3, rng.random((2, *GRID_SHAPE)) < 0.3
    result = fid_kid(pred, gt, device="cpu")
    assert result == {"available": True, "fid": 0.25, "kid_x1000": 250.0}
    assert len(seen["pred"]) == len(seen["gt"]) == 2 * GRID_SHAPE[2]
    assert seen["pred_names"][GRID_SHAPE[2]] == "000001_00.png"
    for grids, images in ((pred, seen["pred"]), (gt, seen["gt"])):
        for n, image in enumerate(images):
            i, z = divmod(n, GRID_SHAPE[2])
            assert image.shape == GRID_SHAPE[:2] and image.dtype == np.uint8
            np.testing.assert_array_equal(image == 255, grids[i, :, :, z])
    assert seen["fid"]["mode"] == "clean" and seen["kid"]["mode"] == "clean"


def test_the_fingerprint_follows_what_predicts_not_descriptive_metadata(tiny_checkpoint):
    from scenesense_explore.predictor.calibration import METADATA_KEY
    from scenesense_explore.predictor.checkpoint import fingerprint, update_metadata

    directory = tiny_checkpoint()
    before = fingerprint(directory)
    update_metadata(directory, command="train ...", commit="abc1234", data="runs/data/x")
    assert fingerprint(directory) == before, "a description is not another predictor"
    update_metadata(directory, **{METADATA_KEY: {"kind": "levels", "table": [0.1, 0.9]}})
    calibrated = fingerprint(directory)
    assert calibrated != before, "another calibration predicts otherwise"
    weights = directory / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 1
    weights.write_bytes(bytes(data))
    assert fingerprint(directory) not in (before, calibrated)
