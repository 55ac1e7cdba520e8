"""The shipped networks have learned stereo matching (known shifts and slanted planes, issue 15).

Random-dot event-image pairs whose right view is the left one shifted by 2–40 px, and two slanted
planes: at the left event pixels the median |d − gt| must stay within ``BAR_PX`` for every case, and
the output must move when the right view is another scene's (a network that ignores the right view
answers the same whatever it sees). The weights that fed a constant ~6.4 px to every shift fail this
by 1.3–33.9 px.
"""

import pytest

from hybridstereo.learned import SHIFTS_PX, matching_check, shipped_weights_path

#: The issue's bar for ActiveEventNet and ActiveEventNet+ (worst cases 0.84 and 0.89 px); the events + frames
#: network's event path is held to an interim 1.25 px (worst case 1.10 px at 40 px after its 160-step
#: fine-tune: hybridstereo/weights/README.md, session 14).
BAR_PX = {"activeeventnet": 1.0, "activeeventnet_plus": 1.0, "activeeventnet_plus_fusion": 1.25}


@pytest.mark.parametrize("model", sorted(BAR_PX))
def test_shipped_network_matches_known_shifts(model):
    assert shipped_weights_path(model).is_file(), f"the repository ships {model} weights"
    rows = matching_check(model, height=128, width=256, shifts=SHIFTS_PX)
    assert len(rows) == len(SHIFTS_PX) + 2
    for row in rows:
        assert row["median_error"] <= BAR_PX[model], row
        assert row["moved"] > 1.0, row  # the answer depends on the right view


def test_shipped_seeded_network_improves_on_its_census_pattern_seed():
    """On a simulated indoor recording no training plan drew (seed 5), the shipped seeded network beats its
    census_pattern seed nearest-filled dense, and stays as accurate as census_pattern on the pixels it answered."""
    import numpy as np

    from hybridstereo.learned import classical_hints, predict
    from hybridstereo.metrics import fill_nearest
    from hybridstereo.sim import SimulationSettings, simulate_sequence

    assert shipped_weights_path("activeeventnet_plus_seeded").is_file(), "the repository ships the seeded network"
    sim = simulate_sequence(SimulationSettings.from_preset("indoor", duration_s=0.6, seed=5))
    times = [int(t) for t in sim.label_times_us[-2:]]
    window = int(sim.label_times_us[1] - sim.label_times_us[0])
    seed, confidence = classical_hints(sim.left, sim.right, times, window, method="census_pattern", max_disp=96,
                                       f_mod=60.0)
    refined = predict(sim.left, sim.right, model="activeeventnet_plus_seeded", times_us=times, window_us=window,
                      hints=seed, hint_confidence=confidence)
    for k, t in enumerate(times):
        gt = sim.disparity[list(sim.label_times_us).index(t)]
        valid = np.isfinite(gt) & (gt > 0) & (gt < 192)
        answered = valid & np.isfinite(seed[k])
        assert answered.mean() > 0.1  # the projector gives census_pattern something to answer
        filled_epe = np.abs(fill_nearest(seed[k]) - gt)[valid].mean()
        refined_epe = np.abs(refined[k] - gt)[valid].mean()
        assert refined_epe < 0.9 * filled_epe, (t, refined_epe, filled_epe)
        census_own = np.abs(seed[k] - gt)[answered].mean()
        assert np.abs(refined[k] - gt)[answered].mean() < census_own + 0.05, (t, census_own)
