"""The event-camera model (DESIGN §5): per-pixel state, noise, arbiter; counter-based random streams.

Every random number comes from a Philox generator keyed by ``(seed, camera, purpose, block)``,
so the same block of time gets the same numbers however a sequence is cut into chunks.
"""

from __future__ import annotations

import math

import numpy as np

from ._kernels import (PARALLEL_MIN_PIXELS, _crossing, event_block_kernel, event_block_kernel_serial,
                       readout_kernel)
from ._settings import EventCameraSettings

_PURPOSE_THRESHOLDS, _PURPOSE_INIT, _PURPOSE_SHOT, _PURPOSE_APS = 1, 2, 3, 4


def philox(seed: int, camera: int, purpose: int, counter: int = 0) -> np.random.Generator:
    """Counter-based generator for one (seed, camera, purpose, counter) key."""
    return np.random.Generator(np.random.Philox(np.random.SeedSequence([int(seed), int(camera), int(purpose),
                                                                        int(counter)])))


def shot_noise_rate_hz(irradiance, settings: EventCameraSettings) -> np.ndarray:
    """Shot-noise event rate per pixel (both polarities): ``shot_noise_hz · min(1/√I, dark_gain)``.

    Parameters
    ----------
    irradiance : float or ndarray
        Pixel irradiance (relative units, 1 = lit room).
    """
    i = np.maximum(np.asarray(irradiance, dtype=np.float64), 1e-12)
    return settings.shot_noise_hz * np.minimum(1.0 / np.sqrt(i), settings.shot_noise_dark_gain)


def event_block_reference(A, P, steps: dict, state: dict, settings: EventCameraSettings):
    """Plain NumPy version of :func:`~hybridstereo.sim._kernels.event_block_kernel` (tests only).

    Steps are vectorised over pixels; events of a step are found by threshold counting and
    their times by the same crossing solver. Returns (t_s, pixel, polarity) sorted by
    (pixel, time) and updates ``state`` (``lf``, ``ref``, ``last_t``) in place.
    """
    c = settings
    lf, ref, last_t = state["lf"], state["ref"], state["last_t"]
    c_on, c_off = state["c_on"], state["c_off"]
    drift = c.leak_hz * c_on
    ts, idx, pol = [], [], []
    for j in range(len(steps["ta"])):
        g, fa, fb = steps["g"][j], steps["fa"][j], steps["fb"][j]
        a0, a1 = A[g].astype(np.float64), A[g + 1].astype(np.float64)
        p0, p1 = P[g].astype(np.float64), P[g + 1].astype(np.float64)
        ia = (a0 + (a1 - a0) * fa) * steps["aa"][j] + (p0 + (p1 - p0) * fa) * steps["ma"][j]
        ib = (a0 + (a1 - a0) * fb) * steps["ab"][j] + (p0 + (p1 - p0) * fb) * steps["mb"][j]
        la, lb = np.log(ia + c.log_eps), np.log(ib + c.log_eps)
        dt = steps["tb"][j] - steps["ta"][j]
        b = (lb - la) / dt
        if c.photoreceptor:
            im = 0.5 * (ia + ib)
            tau = 1.0 / (2 * math.pi * c.bandwidth_hz * im / (im + c.bandwidth_half_irradiance))
            kk = lf - la + b * tau
            lf_end = la + b * (dt - tau) + kk * np.exp(-dt / tau)
        else:
            tau = np.zeros_like(la)
            kk = np.zeros_like(la)
            lf_end = lb
        d_end = lf_end - (ref - drift * dt)
        n_on = np.where(d_end >= c_on, np.floor(d_end / c_on), 0).astype(np.int64)
        n_off = np.where(d_end <= -c_off, np.floor(-d_end / c_off), 0).astype(np.int64)
        n = np.minimum(n_on + n_off, 64)
        step_c = np.where(n_on > 0, c_on, -c_off)
        for i in np.flatnonzero(n):
            lt = last_t[i]
            for e in range(1, n[i] + 1):
                level = ref[i] + e * step_c[i]
                s = _crossing.py_func(level, dt, la[i], b[i], tau[i], kk[i], lf[i], lf_end[i], drift[i])
                t_ev = steps["ta"][j] + s
                if t_ev >= lt + c.refractory_us * 1e-6:
                    ts.append(t_ev)
                    idx.append(i)
                    pol.append(1 if n_on[i] > 0 else 0)
                    lt = t_ev
            last_t[i] = lt
        ref[:] = ref - drift * dt + n * step_c
        lf[:] = lf_end
    t = np.array(ts, dtype=np.float64)
    i = np.array(idx, dtype=np.int64)
    p = np.array(pol, dtype=np.uint8)
    order = np.lexsort((t, i))
    return t[order], i[order], p[order]


class EventCamera:
    """State of one simulated event camera (pixels, arbiter) between blocks.

    Parameters
    ----------
    settings : EventCameraSettings
    n_pixels : int
    seed : int
    camera : int
        0 left, 1 right (keys the random streams).
    """

    def __init__(self, settings: EventCameraSettings, n_pixels: int, *, seed: int, camera: int):
        self.settings = settings
        self.n_pixels = n_pixels
        self.seed = seed
        self.camera = camera
        g = philox(seed, camera, _PURPOSE_THRESHOLDS)
        c, s = settings.contrast_threshold, settings.threshold_sigma
        lo, hi = 0.4 * c, 2.5 * c
        self.c_on = np.clip(g.normal(c, s, n_pixels), lo, hi)
        self.c_off = np.clip(g.normal(c, s, n_pixels), lo, hi)
        self.lf = None
        self.ref = None
        self.last_t = np.full(n_pixels, -np.inf)
        self.last_out = -np.inf
        self.dropped = 0
        self.delayed = 0
        self.max_delay_s = 0.0
        self.n_events = 0
        self._cap = 4096

    def initialise(self, irradiance0: np.ndarray) -> None:
        """Steady state at t = 0: filtered level = input, memorised level uniform between the thresholds.

        ``L − ref`` is drawn uniformly in ``(−C_off, C_on)``, as for a pixel that fired at some
        unknown time before the recording started.
        """
        l0 = np.log(irradiance0.astype(np.float64) + self.settings.log_eps)
        u = philox(self.seed, self.camera, _PURPOSE_INIT).random(self.n_pixels)
        self.lf = l0.copy()
        self.ref = l0 - (u * (self.c_on + self.c_off) - self.c_off)

    def pixel_events(self, A: np.ndarray, P: np.ndarray, steps: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Threshold-crossing events of one block: (t_s, pixel index, polarity), unsorted."""
        c = self.settings
        n_ranges = 64
        while True:
            lf, ref, last_t = self.lf.copy(), self.ref.copy(), self.last_t.copy()
            cap = self._cap
            out_t = np.empty(n_ranges * cap)
            out_i = np.empty(n_ranges * cap, dtype=np.int64)
            out_p = np.empty(n_ranges * cap, dtype=np.uint8)
            counts = np.zeros(n_ranges, dtype=np.int64)
            kernel = event_block_kernel if self.n_pixels >= PARALLEL_MIN_PIXELS else event_block_kernel_serial
            kernel(A, P, steps["g"], steps["fa"], steps["fb"], steps["ma"], steps["mb"], steps["aa"],
                               steps["ab"], steps["ta"], steps["tb"], lf, ref, last_t, self.c_on, self.c_off,
                               c.log_eps, c.photoreceptor, c.bandwidth_hz, c.bandwidth_half_irradiance,
                               c.refractory_us * 1e-6, c.leak_hz, n_ranges, cap, out_t, out_i, out_p, counts)
            if (counts <= cap).all():
                break
            self._cap = cap * 4
        self.lf, self.ref, self.last_t = lf, ref, last_t
        if counts.max() < cap // 8 and cap > 4096:
            self._cap = cap // 2
        elif counts.max() > cap // 2:
            self._cap = cap * 2
        sel = np.concatenate([np.arange(r * cap, r * cap + counts[r]) for r in range(n_ranges)])
        return out_t[sel], out_i[sel], out_p[sel]

    def shot_noise(self, block: int, t0_s: float, t1_s: float, irradiance_at) -> tuple:
        """Shot-noise events of one block (Poisson, thinned by the local irradiance).

        ``irradiance_at(pixels, t_s)`` returns the irradiance of those pixels at those times.
        """
        c = self.settings
        if c.shot_noise_hz == 0:
            return np.empty(0), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.uint8)
        g = philox(self.seed, self.camera, _PURPOSE_SHOT, block)
        r_max = c.shot_noise_hz * c.shot_noise_dark_gain
        n = g.poisson(r_max * self.n_pixels * (t1_s - t0_s))
        pix = g.integers(0, self.n_pixels, n)
        t = t0_s + g.random(n) * (t1_s - t0_s)
        u = g.random(n)
        p = g.integers(0, 2, n).astype(np.uint8)
        keep = u * r_max < shot_noise_rate_hz(irradiance_at(pix, t), c)
        return t[keep], pix[keep], p[keep]

    def readout(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pass time-sorted events through the arbiter: (departure times, kept mask)."""
        c = self.settings
        out_t = np.empty_like(t_s)
        keep = np.empty(t_s.shape, dtype=np.bool_)
        self.last_out, dropped, delayed, max_delay = readout_kernel(t_s, 1.0 / c.readout_rate_hz,
                                                                     c.max_delay_us * 1e-6, self.last_out,
                                                                     out_t, keep)
        self.dropped += int(dropped)
        self.delayed += int(delayed)
        self.max_delay_s = max(self.max_delay_s, float(max_delay))
        return out_t[keep], keep
