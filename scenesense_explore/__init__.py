"""SceneSense Explore: does predicting unseen 3D occupancy make exploration faster and safer?

Rooms, upstream to downstream: houses -> sensors -> mapping -> metrics -> env -> predictor ->
planners. A room imports only from rooms upstream of it.
"""

import warnings as _warnings

import gymnasium as _gym

# numba probes TBB first and warns when the system's TBB is too old; it then falls back to
# another threading layer, which is what we want on every machine.
_warnings.filterwarnings("ignore", message="The TBB threading layer requires")

__version__ = "0.1.0"

_gym.register(
    id="SceneSenseExplore-v0",
    entry_point="scenesense_explore.env:SceneSenseExploreEnv",
    max_episode_steps=2000,
)
