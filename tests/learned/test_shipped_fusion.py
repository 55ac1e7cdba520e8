"""The shipped events + frames network (issue 16): it reads the APS frames, and with them it beats the floor
and its own events-only answer on a simulated recording no training plan drew."""

import numpy as np

from hybridstereo.learned import predict, shipped_weights_path
from hybridstereo.metrics import oracle_constant
from hybridstereo.sim import APSSettings, SimulationSettings, simulate_sequence


def _epe(pred, gt, valid):
    return float(np.abs(pred - gt)[valid].mean())


def test_shipped_fusion_reads_the_frames_and_they_help():
    assert shipped_weights_path("activeeventnet_plus_fusion").is_file(), "the repository ships the fusion weights"
    sim = simulate_sequence(SimulationSettings.from_preset("indoor", duration_s=0.5, seed=7,
                                                           aps=APSSettings(rate_hz=15.0)))
    times = [int(t) for t in sim.label_times_us[-2:]]
    window = int(sim.label_times_us[1] - sim.label_times_us[0])
    frames = dict(frames_left=sim.frames_left, frames_right=sim.frames_right, frame_times_us=sim.frame_times_us)
    fused = predict(sim.left, sim.right, model="activeeventnet_plus_fusion", times_us=times, window_us=window,
                    **frames)
    events_only = predict(sim.left, sim.right, model="activeeventnet_plus_fusion", times_us=times, window_us=window)
    for k, t in enumerate(times):
        gt = sim.disparity[list(sim.label_times_us).index(t)]
        valid = np.isfinite(gt) & (gt > 0) & (gt < 96)
        floor = _epe(np.full(gt.shape, oracle_constant(gt, max_disp=96), np.float32), gt, valid)
        assert np.median(np.abs(fused[k] - events_only[k])[valid]) > 0.02, t  # the frames change the answer
        assert _epe(fused[k], gt, valid) < min(floor / 2, _epe(events_only[k], gt, valid)), (t, floor)
