"""A synthetic social-navigation world (numpy and OpenCV) that writes raw recordings in the genuine formats.

scenes (seeded families) -> simulate (social-force pedestrians, a planner that avoids them and the obstacles)
-> render (the robot's pinhole camera) -> export (`autotraces-world`: SCAND bags, RECON HDF5, GNM folders).
All synthetic data lives here: also `takeover_recordings` (`autotraces-takeover`: the expert's way back
from the states a driver leads into), `synthetic_data` (a suite's recordings, converted and split) and
`sample_data` (`autotraces-sample-data`: a small dataset in the contract from analytic paths).
"""

from .configuration_world import WorldConfig
from .export import generate
from .render import Camera, Renderer
from .scenes import FAMILIES, Scene, episode_scene, make_scene
from .simulate import Episode, SimulationSettings, simulate

__all__ = [
    "FAMILIES",
    "Camera",
    "Episode",
    "Renderer",
    "Scene",
    "SimulationSettings",
    "WorldConfig",
    "episode_scene",
    "generate",
    "make_scene",
    "simulate",
]
