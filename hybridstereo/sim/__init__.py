"""Active stereo event simulator: scenes, IR dot projector, DAVIS-style event cameras, ground truth.

Quick start::

    from hybridstereo.sim import SimulationSettings, simulate_sequence
    result = simulate_sequence(SimulationSettings.from_preset("indoor", duration_s=0.5, seed=0))
    result.left, result.right            # EventStream of the rectified ideal rig
    result.label_times_us, result.disparity   # int64 [N], float32 [N, H, W] (NaN invalid), left view

Lens distortion is optional (``RigSettings(distortion_left=(k1, k2, p1, p2, k3), ...)``, OpenCV
radtan): the events and frames are then raw, the labels stay rectified, and
``StereoRectifier(result.calibration)`` maps the events onto the labels' frame.

Sequences on disk (DESIGN §3): :func:`write_sequence`, :func:`simulate_dataset`, or the
``hybridstereo simulate`` / ``hybridstereo simulate-dataset`` commands. A real rectified pair
(Middlebury motorcycle) becomes an active recording with :func:`stereo_pair_source` — for
evaluation only, never for training; :func:`write_unseen_dataset` writes scenes no training plan uses
(other textures, sliding layers, strong slant) for the same purpose. DESIGN §5 describes the event model and the projector.
"""

from ._camera import EventCamera, event_block_reference, shot_noise_rate_hz
from ._dataset import DatasetPlan, sequence_name, simulate_dataset, write_sequence
from ._errors import SimulationError
from ._projector import DotPattern, make_dot_pattern, modulation, square_edges
from ._render import RaycastSource, ViewSample, disparity_from_depths
from ._scene import PRESETS, Motion, Scene, SceneObject, Texture, build_scene, rotation_matrix
from ._settings import (APSSettings, EventCameraSettings, ProjectorSettings, RigSettings, SamplingSettings,
                        SimulationSettings)
from ._simulate import (SimulationChunk, SimulationResult, Simulator, ideal_calibration, simulate_sequence,
                        simulation_meta)
from ._stereo_pair import StereoPairSource, motorcycle_settings, stereo_pair_source
from ._unseen import UNSEEN_SCENES, unseen_scene, unseen_settings, write_unseen_dataset

__all__ = [
    "APSSettings", "DatasetPlan", "DotPattern", "EventCamera", "EventCameraSettings", "Motion", "PRESETS",
    "ProjectorSettings", "RaycastSource", "RigSettings", "SamplingSettings", "Scene", "SceneObject",
    "SimulationChunk", "SimulationError", "SimulationResult", "SimulationSettings", "Simulator",
    "StereoPairSource", "Texture", "ViewSample", "build_scene", "disparity_from_depths", "event_block_reference",
    "ideal_calibration", "make_dot_pattern", "modulation", "motorcycle_settings", "rotation_matrix",
    "sequence_name", "shot_noise_rate_hz", "simulate_dataset", "simulate_sequence", "simulation_meta",
    "square_edges", "stereo_pair_source", "write_sequence", "UNSEEN_SCENES", "unseen_scene", "unseen_settings",
    "write_unseen_dataset",
]
