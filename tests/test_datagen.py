import json

import numpy as np
import pytest

from scenesense_explore.houses import generate_house
from scenesense_explore.predictor.data import load_shards
from scenesense_explore.runners.datagen import DatagenConfig, generate


def test_ground_truth_crop_is_an_exact_window():
    gt = generate_house(0).ground_truth
    key_lo = np.round(gt.origin / gt.voxel_size).astype(int)
    crop = gt.crop_keys(key_lo + [5, 7, 0], (40, 40, 23))
    np.testing.assert_array_equal(crop, gt.occupancy[5:45, 7:47, :23])
    edge = gt.crop_keys(key_lo - [10, 10, 0], (40, 40, 23))
    assert not edge[:10].any() and not edge[:, :10].any()
    np.testing.assert_array_equal(edge[10:, 10:], gt.occupancy[:30, :30, :23])


@pytest.mark.slow
def test_datagen_writes_aligned_resumable_shards(tmp_path):
    cfg = DatagenConfig(split="val", houses=1, episode_time_s=6.0, record_every_s=1.0, points=64)
    paths = generate(cfg, tmp_path, progress=False)
    assert len(paths) == 1 and paths[0].name == "val_house00008.npz"
    with np.load(paths[0]) as shard:
        local_map, gt = shard["local_map"], shard["gt"]
        assert shard["points"].shape == (len(local_map), 64, 6) and len(shard["pose"]) == len(gt)
    assert local_map.shape[1:] == (40, 40, 23) and len(local_map) >= 5
    # what the running map saw occupied is (almost always) occupied in the ground truth
    assert gt[local_map == 1].mean() > 0.95 and gt[local_map == 0].mean() < 0.02
    stamp = paths[0].stat().st_mtime_ns
    generate(cfg, tmp_path, progress=False)  # resumes: the shard is kept, not rewritten
    assert paths[0].stat().st_mtime_ns == stamp
    assert json.loads((tmp_path / "index.json").read_text())["shards"] == [paths[0].name]
    assert len(load_shards(tmp_path)) == len(gt)


def test_datagen_other_generator_settings_and_house_files(tmp_path):
    import pytest
    from PIL import Image

    with pytest.raises(ValueError, match="generator must be one of"):
        DatagenConfig(generator="nope")
    cfg = DatagenConfig(split="test", houses=1, episode_time_s=2.0, points=16)
    bare_cfg = DatagenConfig(**{**cfg.__dict__, "generator": "wide-thin-bare", "points": 0})
    bare = generate(bare_cfg, tmp_path, progress=False)
    assert [p.name for p in bare] == ["wide-thin-bare_test_house00009.npz"]
    with np.load(bare[0]) as shard:  # no point clouds asked for, none stored
        assert "points" not in shard.files and len(shard["gt"]) == len(shard["pose"])
    plan = np.full((80, 100), 255, np.uint8)
    plan[:, 48:50] = 0
    plan[30:50, 48:50] = 255
    Image.fromarray(plan).save(tmp_path / "room.png")
    files = DatagenConfig(**{**cfg.__dict__, "house_files": (str(tmp_path / "room.png"),)})
    out = generate(files, tmp_path / "plans", progress=False)
    assert [p.name for p in out] == ["room.npz"]
    assert json.loads((tmp_path / "plans" / "index.json").read_text())["config"]["house_files"]


def test_datagen_policies_take_turns_and_runs_share_a_folder(tmp_path):
    import pytest

    with pytest.raises(ValueError, match="policies"):
        DatagenConfig(policies=("teleport",))
    with pytest.raises(ValueError, match="policies"):
        DatagenConfig(policies=())
    cfg = DatagenConfig(
        split="train",
        houses=2,
        episode_time_s=3.0,
        points=0,
        generator="varied",
        policies=("optimistic", "conservative-rh"),
    )
    first = generate(cfg, tmp_path, progress=False)
    assert [p.name for p in first] == ["varied_train_house00000.npz", "varied_train_house00001.npz"]
    policies = [str(np.load(p)["policy"]) for p in first]
    assert policies == ["optimistic", "conservative-rh"]
    # a second run over later seeds into the same folder: the index lists both runs
    later = DatagenConfig(**{**cfg.__dict__, "houses": 1, "first_seed": 5})
    second = generate(later, tmp_path, progress=False)
    assert [p.name for p in second] == ["varied_train_house00005.npz"]
    # the policy goes by the house's place in its split (5th), not by the run that made it
    assert str(np.load(second[0])["policy"]) == "conservative-rh"
    index = json.loads((tmp_path / "index.json").read_text())
    assert index["all_shards"] == sorted(p.name for p in first + second)
    assert len(index["runs"]) == 2
    # a run repeated does not add itself twice
    generate(later, tmp_path, progress=False)
    assert len(json.loads((tmp_path / "index.json").read_text())["runs"]) == 2
    assert len(load_shards(tmp_path, with_maps=True)) > 0


def test_cli_datagen_policies_and_first_seed(tmp_path):
    from scenesense_explore.cli import main

    out = tmp_path / "d"
    args = ["datagen", "--split", "val", "--houses", "1", "--first-seed", "20", "--no-points"]
    assert (
        main([*args, "--episode-time", "2", "--policies", "optimistic-rh", "--out", str(out)]) == 0
    )
    shard = next(out.glob("*.npz"))
    assert shard.name == "val_house00028.npz" and str(np.load(shard)["policy"]) == "optimistic-rh"
