"""Does a network match? Known-shift event-image pairs and the error at the left event pixels.

A network that has learned stereo answers each pair's shift; one that has not answers about the
same disparity whatever the right view shows. :func:`matching_check` renders random-dot pairs
(:mod:`._curriculum`, no misses or noise) at constant shifts and on slanted planes, and reports per
case the median |d − gt| over the left event pixels whose match lies inside the right view, and how
much the output moves when the right view is replaced by another scene's.
"""

from __future__ import annotations

import numpy as np

from ._curriculum import CurriculumSettings, render_pair
from ._data import decode_paper_codes

#: Constant shifts (px) of the default check.
SHIFTS_PX = (2, 4, 8, 12, 16, 24, 32, 40)


def _cases(height, width, shifts, planes):
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    for shift in shifts:
        yield f"shift {shift:g} px", np.full((height, width), float(shift))
    for d0, dx, dy in planes:
        yield f"plane {d0:g}+{dx:g}x+{dy:g}y", d0 + dx * xx + dy * yy


def matching_check(model="activeeventnet", *, weights=None, height: int = 128, width: int = 256,
                   shifts=SHIFTS_PX, planes=((6.0, 0.04, 0.0), (20.0, -0.03, 0.02)), seed: int = 0,
                   precision: str = "fp32") -> list[dict]:
    """Median |d − gt| at the left event pixels, per known-shift case, for a network.

    Parameters
    ----------
    model, weights, precision
        As :func:`~hybridstereo.learned.predict` (a model name with shipped or given weights, or a network).
    height, width : int
        Image size (px).
    shifts : sequence of float
        Constant disparities (px).
    planes : sequence of (d0, dx, dy)
        Slanted planes ``d = d0 + dx·x + dy·y`` (px).
    seed : int

    Returns
    -------
    list of dict
        Per case: ``case``, ``median_error`` (px), ``mean_prediction`` (px, at the scored pixels),
        ``mean_gt``, ``moved`` (median |Δd| at those pixels when the right view is another scene's).
    """
    from ._models import ActiveEventNet
    from ._predict import load_network, predict

    net = load_network(model, weights)
    bins = 1 if isinstance(net, ActiveEventNet) else int(net.settings.num_bins)
    clean = CurriculumSettings(max_disp=max(8, int(net.settings.max_disp)), miss_rate=(0.0, 0.0),
                               noise_rate=(0.0, 0.0), camera_miss_rate=(0.0, 0.0), hot_pixels=False)
    out = []
    for k, (name, disparity) in enumerate(_cases(height, width, shifts, planes)):
        rng = np.random.default_rng([seed, k])
        left, right, gt = render_pair(rng, height, width, num_bins=bins, settings=clean, disparity=disparity)
        _, other, _ = render_pair(rng, height, width, num_bins=bins, settings=clean, disparity=disparity)
        pairs = [(decode_paper_codes(left), decode_paper_codes(r)) for r in (right, other)]
        if bins == 1:
            pairs = [(a[0], b[0]) for a, b in pairs]
        pred, swapped = (predict(a.numpy(), b.numpy(), model=net, precision=precision) for a, b in pairs)
        ys, xs = np.nonzero(left[-1] > 0)
        inside = xs - gt[ys, xs] >= 0
        ys, xs = ys[inside], xs[inside]
        err = np.abs(pred[ys, xs] - gt[ys, xs])
        out.append({"case": name, "median_error": float(np.median(err)), "mean_prediction": float(pred[ys, xs].mean()),
                    "mean_gt": float(gt[ys, xs].mean()), "moved": float(np.median(np.abs(pred - swapped)[ys, xs]))})
    return out
