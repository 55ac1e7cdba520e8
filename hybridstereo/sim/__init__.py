"""Active stereo event simulator: scenes, IR dot projector, DAVIS-style event cameras, ground truth.

Quick start::

    from hybridstereo.sim import SimulationSettings, simulate_sequence
    result = simulate_sequence(SimulationSettings.from_preset("indoor", duration_s=0.5, seed=0))
    result.left, result.right            # EventStream of the rectified ideal rig
    result.label_times_us, result.disparity   # int64 [N], float32 [N, H, W] (NaN invalid), left view

DESIGN §5 describes the event model and the projector.
"""

from ._camera import EventCamera, event_block_reference, shot_noise_rate_hz
from ._errors import SimulationError
from ._projector import DotPattern, make_dot_pattern, modulation, square_edges
from ._render import RaycastSource, ViewSample, disparity_from_depths
from ._scene import PRESETS, Motion, Scene, SceneObject, Texture, build_scene, rotation_matrix
from ._settings import (APSSettings, EventCameraSettings, ProjectorSettings, RigSettings, SamplingSettings,
                        SimulationSettings)
from ._dataset import DatasetPlan, sequence_name, simulate_dataset, write_sequence
from ._stereo_pair import StereoPairSource, motorcycle_settings, stereo_pair_source
from ._simulate import (SimulationChunk, SimulationResult, Simulator, ideal_calibration, simulate_sequence,
                        simulation_meta)

__all__ = [
    "APSSettings", "DatasetPlan", "DotPattern", "EventCamera", "EventCameraSettings", "Motion", "PRESETS", "ProjectorSettings",
    "RaycastSource", "RigSettings", "SamplingSettings", "Scene", "SceneObject", "SimulationChunk",
    "SimulationError", "SimulationResult", "SimulationSettings", "Simulator", "Texture", "ViewSample",
    "build_scene", "disparity_from_depths", "event_block_reference", "ideal_calibration", "make_dot_pattern",
    "modulation", "rotation_matrix", "shot_noise_rate_hz", "simulate_sequence", "simulation_meta", "square_edges",
    "StereoPairSource", "motorcycle_settings", "sequence_name", "simulate_dataset", "stereo_pair_source",
    "write_sequence",
]
