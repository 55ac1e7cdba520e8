"""The shipped networks have learned stereo matching (known shifts and slanted planes, issue 15).

Random-dot event-image pairs whose right view is the left one shifted by 2–40 px, and two slanted
planes: at the left event pixels the median |d − gt| must stay within ``BAR_PX`` for every case, and
the output must move when the right view is another scene's (a network that ignores the right view
answers the same whatever it sees). The weights that fed a constant ~6.4 px to every shift fail this
by 1.3–33.9 px.
"""

import pytest

from hybridstereo.learned import SHIFTS_PX, matching_check, shipped_weights_path

#: The issue's bar, for both shipped networks (worst cases 0.84 and 0.82 px: hybridstereo/weights/README.md).
BAR_PX = {"activeeventnet": 1.0, "activeeventnet_plus": 1.0}


@pytest.mark.parametrize("model", sorted(BAR_PX))
def test_shipped_network_matches_known_shifts(model):
    assert shipped_weights_path(model).is_file(), f"the repository ships {model} weights"
    rows = matching_check(model, height=128, width=256, shifts=SHIFTS_PX)
    assert len(rows) == len(SHIFTS_PX) + 2
    for row in rows:
        assert row["median_error"] <= BAR_PX[model], row
        assert row["moved"] > 1.0, row  # the answer depends on the right view
