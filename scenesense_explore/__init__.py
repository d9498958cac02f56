"""SceneSense Explore: does predicting unseen 3D occupancy make exploration faster and safer?"""

__version__ = "0.1.0"
