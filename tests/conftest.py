import os

import pytest
from hypothesis import settings

settings.register_profile("ci", max_examples=40, deadline=None)
settings.register_profile("dev", max_examples=20, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(scope="session")
def house0():
    from scenesense_explore.houses import generate_house

    return generate_house(0)


@pytest.fixture
def tiny_checkpoint(tmp_path):
    """Makes a checkpoint of a two-level 8-16 channel U-Net with random weights (DDPM, 2
    steps) in a number format, under ``tmp_path``: fast enough for tests that load,
    calibrate or share one."""

    def make(precision: str = "float32"):
        from scenesense_explore.predictor import save_checkpoint
        from scenesense_explore.predictor.config import PredictorConfig, UNetConfig
        from scenesense_explore.predictor.model import build_model

        config = PredictorConfig(
            name="tiny",
            unet=UNetConfig((8, 16), (False, True), 1, attention_head_dim=8, norm_num_groups=4),
            sampler="ddpm",
            steps=2,
            guidance=1.0,
            precision=precision,
        )
        return save_checkpoint(tmp_path / f"tiny-{precision}", build_model(config, seed=0), config)

    return make
