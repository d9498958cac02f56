"""SceneSense Explore: does predicting unseen 3D occupancy make exploration faster and safer?

Rooms, upstream to downstream: houses -> sensors -> mapping -> metrics -> {env, predictor,
planners} -> runners -> cli. A room imports only from rooms upstream of it; planner plugins
need neither the env nor torch. Importing the package registers the Gymnasium env and changes
no other global state.
"""

import gymnasium as _gym

__version__ = "0.1.0"

_gym.register(
    id="SceneSenseExplore-v0",
    entry_point="scenesense_explore.env:SceneSenseExploreEnv",
    max_episode_steps=2000,
)
_gym.register(
    id="SceneSensePredictExplore-v0",
    entry_point="scenesense_explore.runners.observation:make_predict_env",
    max_episode_steps=2000,
)
