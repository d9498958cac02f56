"""SceneSense Explore: does predicting unseen 3D occupancy make exploration faster and safer?"""

__version__ = "0.1.0"

import warnings as _warnings

# numba probes TBB first and warns when the system's TBB is too old; it then falls back to
# OpenMP or its own work queue, which is what we want on every machine.
_warnings.filterwarnings("ignore", message="The TBB threading layer requires")
