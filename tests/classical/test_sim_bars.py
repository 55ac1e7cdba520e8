"""Issue bars on the simulator's scenes (slow: each scene simulates for tens of seconds).

Run with ``.venv/bin/pytest tests/classical/test_sim_bars.py -m slow -q``.
"""

import numpy as np
import pytest

from hybridstereo import representations as rep
from hybridstereo.classical import census_sgm, from_opencv_disparity, pattern_sgm, SGBMSettings
from hybridstereo.metrics import evaluate

pytestmark = pytest.mark.slow
WINDOW_US = 50_000


def _scene(preset, **kwargs):
    from hybridstereo.sim import SimulationSettings, simulate_sequence

    r = simulate_sequence(SimulationSettings.from_preset(preset, duration_s=0.3, seed=0, **kwargs))
    return r.left, r.right, np.asarray(r.label_times_us), np.asarray(r.disparity, dtype=np.float32)


def _bins(stream, times):
    img = rep.to_single_channel(rep.count_image(stream, times_us=times, window_us=WINDOW_US), mode="sum")
    return rep.normalize_to_uint8(img)


def test_static_projector_off_gives_no_pattern_answers():
    left, right, times, _ = _scene("static", projector=False, motion="static")
    d = pattern_sgm(left, right, times, WINDOW_US, max_disp=64, f_mod=60.0)
    assert np.isfinite(d).mean() < 0.005


@pytest.mark.parametrize("preset, kwargs", [("high-speed", {}), ("indoor", dict(light="low")), ("texture-less", {})])
def test_pattern_aware_beats_plain_event_image(preset, kwargs):
    left, right, times, gt = _scene(preset, **kwargs)
    plain = evaluate(census_sgm(_bins(left, times), _bins(right, times), max_disp=64), gt, max_disp=192)
    aware = evaluate(pattern_sgm(left, right, times, WINDOW_US, max_disp=64), gt, max_disp=192)
    print(f"{preset} {kwargs}: " + ", ".join(f"{k} plain {plain[k]:.4f} / pattern-aware {aware[k]:.4f}"
                                             for k in ("epe", "d1", "density")))
    assert aware["epe"] <= plain["epe"] and aware["d1"] <= plain["d1"] and aware["density"] >= plain["density"]


@pytest.mark.parametrize("paths", [3, 4])
def test_census_no_worse_than_3way_on_active_stereo_bins(paths):
    """The bar compares at (almost) equal density: the defaults trade density for accuracy (measured,
    4 / 3 paths: EPE 0.51 / 0.56, D1 0.030 / 0.032 at density 0.33 vs 3WAY's 1.55 / 0.13 at 0.52), so the
    matcher runs here with the looser checks that match 3WAY's density (uniqueness 0.05, LR ±2 px, P2 120;
    measured 1.16 / 1.48 EPE, D1 0.112 / 0.124 at 0.51 / 0.52)."""
    left, right, times, gt = _scene("indoor")
    l8, r8 = _bins(left, times), _bins(right, times)
    m = SGBMSettings(max_disp=64, mode="3way").create()
    ref = evaluate(np.stack([from_opencv_disparity(m.compute(a, b), 64) for a, b in zip(l8[:, 0], r8[:, 0])]), gt,
                   max_disp=192)
    default = evaluate(census_sgm(l8, r8, max_disp=64, paths=paths), gt, max_disp=192)
    assert default["epe"] < 0.5 * ref["epe"] and default["d1"] < 0.5 * ref["d1"]
    dense = evaluate(census_sgm(l8, r8, max_disp=64, paths=paths, uniqueness=0.05, lr_max_diff=2, P2=120), gt,
                     max_disp=192)
    assert dense["epe"] <= ref["epe"] and dense["d1"] <= ref["d1"] and dense["density"] >= ref["density"] - 0.05
