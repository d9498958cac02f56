"""SceneSense-style occupancy prediction: diffusion inpainting of the unseen local grid.

    predictor = Predictor.load()                      # shipped default (or a checkpoint dir)
    pred = predictor.predict(local_map, k=4, seed=0)  # int8 (40, 40, 23): -1 / 0 / 1
    pred.vote     # float32 (40, 40, 23): fraction of the K samples occupied, observed kept
    pred.samples  # bool (4, 40, 40, 23)

Training: :func:`train` on ``.npz`` shards (see :mod:`.data`); evaluation against the running
map: :func:`evaluate_predictor`; metrics: :mod:`.metrics_eval`.
"""

from scenesense_explore.predictor.calibration import DistanceCalibration, VoteCalibration
from scenesense_explore.predictor.checkpoint import (
    CheckpointError,
    CheckpointNotFoundError,
    load_checkpoint,
    save_checkpoint,
)
from scenesense_explore.predictor.config import (
    GRID_SHAPE,
    PRECISIONS,
    PRESETS,
    SAMPLERS,
    NoiseScheduleConfig,
    PointEncoderConfig,
    PredictorConfig,
    UNetConfig,
    preset,
)
from scenesense_explore.predictor.context import ContextCalibration
from scenesense_explore.predictor.data import load_shards, write_shard
from scenesense_explore.predictor.evaluation import (
    calibrate_checkpoint,
    evaluate_predictor,
    load_eval_data,
)
from scenesense_explore.predictor.frozen import FrozenDenoiser
from scenesense_explore.predictor.model import OccupancyDenoiser, build_model
from scenesense_explore.predictor.predict import DEFAULT_WEIGHTS, Prediction, Predictor
from scenesense_explore.predictor.training import TrainResult, train

__all__ = [
    "DEFAULT_WEIGHTS",
    "GRID_SHAPE",
    "PRECISIONS",
    "PRESETS",
    "SAMPLERS",
    "CheckpointError",
    "CheckpointNotFoundError",
    "ContextCalibration",
    "DistanceCalibration",
    "FrozenDenoiser",
    "NoiseScheduleConfig",
    "OccupancyDenoiser",
    "PointEncoderConfig",
    "Prediction",
    "Predictor",
    "PredictorConfig",
    "TrainResult",
    "UNetConfig",
    "VoteCalibration",
    "build_model",
    "calibrate_checkpoint",
    "evaluate_predictor",
    "load_checkpoint",
    "load_eval_data",
    "load_shards",
    "preset",
    "save_checkpoint",
    "train",
    "write_shard",
]
