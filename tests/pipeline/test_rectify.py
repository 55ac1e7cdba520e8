"""`run` on a raw (distorted) recording: the calibration's rectification puts the answers on the true disparity."""

import numpy as np

from hybridstereo.pipeline import DepthPipeline
from hybridstereo.sim import (ProjectorSettings, RaycastSource, RigSettings, Scene, SceneObject, SimulationSettings,
                              Texture, make_dot_pattern, write_sequence)

LENS_L = (-0.3, 0.1, 0.002, -0.001, 0.0)  # a strong wide-angle lens on each camera
LENS_R = (-0.28, 0.09, -0.001, 0.0015, 0.01)
DEPTH_M = 1.2


def _distorted_plane(tmp_path):
    rig = RigSettings(width=160, height=120, focal_px=340.608 * 160 / 346, distortion_left=LENS_L,
                      distortion_right=LENS_R)
    scene = Scene((SceneObject("plane", (20.0, 20.0), (0.0, 0.0, DEPTH_M), Texture.constant(0.5)),), ambient=1.0)
    projector = ProjectorSettings()
    settings = SimulationSettings.from_preset("static", duration_s=0.35, rig=rig, seed=3)
    source = RaycastSource(scene, rig, projector, make_dot_pattern(projector, np.random.default_rng(3)))
    seq = tmp_path / "raw"
    write_sequence(settings, seq, source=source)
    return seq, rig


def test_a_distorted_recording_is_rectified_onto_the_true_disparity(tmp_path):
    seq, rig = _distorted_plane(tmp_path)
    calibration = seq / "calibration" / "cam_to_cam.yaml"
    truth = rig.focal_px * rig.baseline_m / DEPTH_M
    times = (200_000, 250_000, 300_000)
    results = {}
    for rectify in ("auto", "no"):
        with DepthPipeline(seq, calibration=calibration, method="census", times_us=times, window_us=50_000,
                           max_disp=48, rectify=rectify) as pipeline:
            frames = list(pipeline)
        assert [f.t_us for f in frames] == list(times)
        answers = np.concatenate([f.disparity[np.isfinite(f.disparity)] for f in frames])
        results[rectify] = (float(np.mean(np.abs(answers - truth) < 1.0)), answers.size)
        if rectify == "auto":
            assert frames[0].depth_m is not None
            depth = np.concatenate([f.depth_m[np.isfinite(f.depth_m)] for f in frames])
            assert abs(np.median(depth) - DEPTH_M) < 0.05 * DEPTH_M
    within_rectified, n_rectified = results["auto"]
    within_raw, _ = results["no"]
    # measured: 95.9 % of the rectified answers within 1 px of the plane, 81.1 % of the raw ones
    assert n_rectified > 500 and within_rectified > 0.9, results
    assert within_raw < within_rectified - 0.1, results  # unrectified, the lens bends the epipolar lines
