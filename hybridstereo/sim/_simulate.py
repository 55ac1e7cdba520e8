"""The simulator loop: adaptive scene sampling, exact modulation edges, event cameras, labels, frames."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..events import EVENT_DTYPE, EventStream
from ._camera import _PURPOSE_APS, EventCamera, philox
from ._errors import SimulationError
from ._projector import make_dot_pattern, modulation, square_edges
from ._render import RaycastSource, ViewSample
from ._scene import build_scene
from ._settings import SimulationSettings

_PATTERN_STREAM = 7


@dataclass
class SimulationChunk:
    """What one call of :meth:`Simulator.run` produced (times on the sequence's base, µs).

    Attributes
    ----------
    left, right : EventStream
    label_times_us : ndarray, shape (N,), int64
    disparity : ndarray, shape (N, H, W), float32
        Left-view ground truth, NaN invalid; in the rectified frame (with a distorted rig the
        events are raw: rectify them with the calibration to compare).
    depth_m : ndarray, shape (N, H, W), float32
    frame_times_us : ndarray, shape (F,), int64
        End of each APS exposure.
    frames_left, frames_right : ndarray, shape (F, H, W), uint8
    """

    left: EventStream
    right: EventStream
    label_times_us: np.ndarray
    disparity: np.ndarray
    depth_m: np.ndarray
    frame_times_us: np.ndarray
    frames_left: np.ndarray
    frames_right: np.ndarray


@dataclass
class SimulationResult:
    """A whole simulated sequence (see :func:`simulate_sequence`)."""

    left: EventStream
    right: EventStream
    label_times_us: np.ndarray
    disparity: np.ndarray
    depth_m: np.ndarray
    frame_times_us: np.ndarray
    frames_left: np.ndarray
    frames_right: np.ndarray
    calibration: object
    meta: dict
    stats: dict = field(default_factory=dict)


def _max_log_step(a: ViewSample, b: ViewSample, eps: float, outlier_fraction: float) -> float:
    """Log-intensity change between two samples, on either projector level, over pixels on the same surface.

    Returns the ``1 − outlier_fraction`` quantile of the per-pixel change: pixels crossing a
    discontinuity (occlusion edge, projector shadow boundary) change by a finite step however
    finely time is sampled, so they are left out of the criterion.
    """
    same = a.object_id == b.object_id
    diff = np.zeros(same.shape, dtype=np.float32)
    for level in (0.0, 1.0):
        la = np.log(a.ambient + level * a.projector + eps)
        lb = np.log(b.ambient + level * b.projector + eps)
        np.maximum(diff, np.abs(la - lb), out=diff)
    diff = diff[same]
    if not diff.size:
        return 0.0
    k = min(diff.size - 1, int(math.floor((1.0 - outlier_fraction) * diff.size)))
    return float(np.partition(diff, k)[k])


def ideal_calibration(settings: SimulationSettings):
    """The :class:`~hybridstereo.geometry.StereoCalibration` of the simulated rig.

    Without lens distortion: the ideal rectified rig. With distortion: the same intrinsics and
    extrinsics with each camera's radtan coefficients ``(k1, k2, p1, p2, k3)``, and the stored
    rectification R1 = R2 = I, P1 = [K | 0], P2 = [K | −f·B], so that rectifying the raw events
    (:class:`~hybridstereo.geometry.StereoRectifier`) lands them on the frame of the ground truth.
    """
    from ..geometry import StereoCalibration

    rig = settings.rig
    ideal = StereoCalibration.ideal(rig.width, rig.height, focal_px=rig.focal_px, baseline_m=rig.baseline_m)
    if not rig.is_distorted:
        return ideal
    return StereoCalibration(
        K_left=ideal.K_left, dist_left=np.array(rig.distortion(0)), K_right=ideal.K_right,
        dist_right=np.array(rig.distortion(1)), R=ideal.R, T=ideal.T, width=rig.width, height=rig.height,
        distortion_model="radtan", R1=ideal.R1, R2=ideal.R2, P1=ideal.P1, P2=ideal.P2, Q=ideal.Q)


class Simulator:
    """Stateful simulator: call :meth:`run` with increasing end times; state carries across calls.

    Parameters
    ----------
    settings : SimulationSettings
    source : object, optional
        View source with ``sample(t_s) -> ViewSample``, ``ground_truth(t_s, sample)``,
        ``is_static`` and ``n_renders``; defaults to ray casting the preset's scene.

    Notes
    -----
    Chunk ends must be multiples of ``settings.sampling.block_us`` (or the sequence end):
    blocks are the unit of adaptive sampling and of the random streams, so any chunking on
    block boundaries gives bit-identical output.
    """

    def __init__(self, settings: SimulationSettings, *, source=None):
        if not isinstance(settings, SimulationSettings):
            raise SimulationError(f"settings must be a SimulationSettings, got {type(settings).__name__}")
        self.settings = settings
        rig = settings.rig
        self.height, self.width = rig.height, rig.width
        self.n_pixels = rig.width * rig.height
        if source is None:
            scene = build_scene(settings.preset, motion=settings.motion, light=settings.light, seed=settings.seed)
            pattern = make_dot_pattern(settings.projector, philox(settings.seed, 0, _PATTERN_STREAM))
            source = RaycastSource(scene, rig, settings.projector, pattern)
        self.source = source
        self.cameras = [EventCamera(settings.camera, self.n_pixels, seed=settings.seed, camera=c) for c in (0, 1)]
        self.t_us = 0
        self.duration_us = settings.duration_us
        self._sample = None
        n_labels = int(math.floor(settings.duration_s * settings.label_rate_hz + 1e-9))
        self.label_times_us = np.round(np.arange(1, n_labels + 1) * 1e6 / settings.label_rate_hz).astype(np.int64)
        aps = settings.aps
        if aps.rate_hz > 0:
            n_frames = int(math.floor(settings.duration_s * aps.rate_hz + 1e-9))
            self.frame_times_us = np.round(np.arange(1, n_frames + 1) * 1e6 / aps.rate_hz).astype(np.int64)
        else:
            self.frame_times_us = np.empty(0, dtype=np.int64)
        self._frame_acc = {}
        self.stats = {"geometry_samples": 0, "steps": 0, "blocks": 0, "capped_blocks": 0, "max_log_step": 0.0,
                      "wall_s": 0.0}

    # ------------------------------------------------------------------ sampling
    def _adaptive_samples(self, t0_s: float, t1_s: float, s0: ViewSample) -> tuple[np.ndarray, list]:
        """Geometry samples of one block: endpoints, bisected where the log change is too large."""
        if self.source.is_static:
            return np.array([t0_s, t1_s]), [s0, s0]
        sm = self.settings.sampling
        bound = sm.max_log_step * self.settings.camera.contrast_threshold
        eps = self.settings.camera.log_eps
        den = 2 ** sm.max_depth
        samples = {0: s0, den: self.source.sample(t1_s)}
        capped = False
        worst = 0.0
        stack = [(0, den)]
        while stack:
            a, b = stack.pop()
            change = _max_log_step(samples[a], samples[b], eps, sm.outlier_fraction)
            if change > bound and b - a > 1:
                mid = (a + b) // 2
                samples[mid] = self.source.sample(t0_s + (t1_s - t0_s) * mid / den)
                stack.append((mid, b))
                stack.append((a, mid))
            else:
                capped |= change > bound
                worst = max(worst, change)
        keys = sorted(samples)
        self.stats["capped_blocks"] += int(capped)
        self.stats["max_log_step"] = max(self.stats["max_log_step"], worst)
        times = np.array([t0_s + (t1_s - t0_s) * k / den for k in keys])
        return times, [samples[k] for k in keys]

    def _steps(self, geo_t: np.ndarray, samples: list) -> dict:
        """Step boundaries (geometry samples ∪ square edges ∪ sub-steps of continuous signals)."""
        s = self.settings
        pj = s.projector
        t0, t1 = float(geo_t[0]), float(geo_t[-1])
        cuts = [geo_t]
        projecting = pj.enabled and pj.power > 0
        bound = s.sampling.max_log_step * s.camera.contrast_threshold
        n_sub = 1
        if projecting and pj.modulation == "square":
            cuts.append(square_edges(pj, t0, t1))
        elif projecting:
            s0 = samples[0]
            swing = float(np.max(np.log((s0.ambient + s0.projector + s.camera.log_eps) /
                                        (s0.ambient + s.camera.log_eps))))
            n_half = math.ceil(2.0 * swing / bound)
            n_sub = max(n_sub, math.ceil(n_half * 2 * pj.f_mod_hz * (t1 - t0)))
        if s.ambient_flicker > 0:
            swing = math.log((1 + s.ambient_flicker) / (1 - s.ambient_flicker))
            n_sub = max(n_sub, math.ceil(math.ceil(2.0 * swing / bound) * 2 * s.ambient_flicker_hz * (t1 - t0)))
        if n_sub > 1:
            cuts.append(t0 + (t1 - t0) * np.arange(1, n_sub) / n_sub)
        edges = np.unique(np.concatenate(cuts))
        ta, tb = edges[:-1], edges[1:]
        mid = 0.5 * (ta + tb)
        g = np.clip(np.searchsorted(geo_t, mid, side="right") - 1, 0, len(geo_t) - 2)
        span = geo_t[g + 1] - geo_t[g]
        fa = (ta - geo_t[g]) / span
        fb = (tb - geo_t[g]) / span
        if pj.modulation == "square":
            ma = mb = modulation(pj, mid) if projecting else np.zeros_like(mid)
        else:
            ma = modulation(pj, ta) if projecting else np.zeros_like(mid)
            mb = modulation(pj, tb) if projecting else np.zeros_like(mid)
        aa = self._ambient_factor(ta)
        ab = self._ambient_factor(tb)
        return {"g": g.astype(np.int64), "fa": fa, "fb": fb, "ma": np.ascontiguousarray(ma),
                "mb": np.ascontiguousarray(mb), "aa": aa, "ab": ab, "ta": ta, "tb": tb}

    def _ambient_factor(self, t_s: np.ndarray) -> np.ndarray:
        s = self.settings
        if s.ambient_flicker == 0:
            return np.ones_like(t_s)
        return 1.0 + s.ambient_flicker * np.sin(2 * math.pi * s.ambient_flicker_hz * t_s)

    def _irradiance_at(self, cam: int, geo_t, A, P):
        pj = self.settings.projector

        def at(pix: np.ndarray, t_s: np.ndarray) -> np.ndarray:
            g = np.clip(np.searchsorted(geo_t, t_s), 0, len(geo_t) - 1)
            m = modulation(pj, t_s) if pj.enabled else np.zeros_like(t_s)
            return A[g, pix] * self._ambient_factor(t_s) + P[g, pix] * m

        return at

    # ------------------------------------------------------------------ one block
    def _block(self, t0_us: int, t1_us: int, out: list) -> None:
        t0_s, t1_s = t0_us * 1e-6, t1_us * 1e-6
        if self._sample is None:
            self._sample = self.source.sample(t0_s)
        geo_t, samples = self._adaptive_samples(t0_s, t1_s, self._sample)
        steps = self._steps(geo_t, samples)
        self.stats["geometry_samples"] += len(samples) - 1
        self.stats["steps"] += len(steps["ta"])
        self.stats["blocks"] += 1
        block_index = t0_us // self.settings.sampling.block_us
        for cam, camera in enumerate(self.cameras):
            A = np.ascontiguousarray(np.stack([smp.ambient[cam].ravel() for smp in samples]))
            P = np.ascontiguousarray(np.stack([smp.projector[cam].ravel() for smp in samples]))
            if camera.lf is None:
                camera.initialise(A[0] * steps["aa"][0] + P[0] * steps["ma"][0])
            t_e, i_e, p_e = camera.pixel_events(A, P, steps)
            t_n, i_n, p_n = camera.shot_noise(block_index, t0_s, t1_s, self._irradiance_at(cam, geo_t, A, P))
            t = np.concatenate([t_e, t_n])
            order = np.argsort(t, kind="stable")
            t_out, keep = camera.readout(t[order])
            idx = np.concatenate([i_e, i_n])[order][keep]
            ev = np.empty(idx.size, dtype=EVENT_DTYPE)
            ev["x"] = idx % self.width
            ev["y"] = idx // self.width
            ev["t"] = np.floor(t_out * 1e6 + 1e-6).astype(np.int64)
            ev["p"] = np.concatenate([p_e, p_n])[order][keep]
            camera.n_events += idx.size
            out[cam].append(ev)
            if self.frame_times_us.size:
                self._accumulate_frames(cam, t0_us, t1_us, A, P, steps)
        self._sample = samples[-1]

    # ------------------------------------------------------------------ APS
    def _accumulate_frames(self, cam, t0_us, t1_us, A, P, steps) -> None:
        exp_us = self.settings.aps.exposure_us
        for k, te in enumerate(self.frame_times_us):
            e0, e1 = (te - exp_us) * 1e-6, te * 1e-6
            if e1 <= t0_us * 1e-6 or e0 >= t1_us * 1e-6:
                continue
            acc = self._frame_acc.setdefault((cam, k), np.zeros(self.n_pixels))
            ov = np.minimum(steps["tb"], e1) - np.maximum(steps["ta"], e0)
            for j in np.flatnonzero(ov > 0):
                g = steps["g"][j]
                f = 0.5 * (steps["fa"][j] + steps["fb"][j])
                a = A[g] + (A[g + 1] - A[g]) * f
                p = P[g] + (P[g + 1] - P[g]) * f
                amb = 0.5 * (steps["aa"][j] + steps["ab"][j])
                mod = 0.5 * (steps["ma"][j] + steps["mb"][j])
                acc += (a * amb + p * mod) * ov[j]

    def _finish_frame(self, cam: int, k: int) -> np.ndarray:
        aps = self.settings.aps
        exp_s = aps.exposure_us * 1e-6
        mean_i = self._frame_acc.pop((cam, k), np.zeros(self.n_pixels)) / exp_s
        g = philox(self.settings.seed, cam, _PURPOSE_APS, k)
        electrons_per_unit = aps.full_well * aps.exposure_us / 10_000.0
        electrons = g.poisson(np.maximum(mean_i, 0) * electrons_per_unit).astype(np.float64)
        electrons += g.normal(0.0, aps.read_noise_e, electrons.shape)
        grey = aps.gain * electrons / electrons_per_unit
        return np.clip(np.rint(grey), 0, 255).astype(np.uint8).reshape(self.height, self.width)

    # ------------------------------------------------------------------ public
    def run(self, until_us: int) -> SimulationChunk:
        """Simulate ``[self.t_us, until_us)`` and return its events, labels and frames.

        Labels and frames with times in ``(previous end, until_us]`` are returned.
        """
        until_us = int(until_us)
        block = self.settings.sampling.block_us
        if not self.t_us <= until_us <= self.duration_us:
            raise SimulationError(f"until_us must be in [{self.t_us}, {self.duration_us}] µs (current time .. "
                                  f"sequence end), got {until_us}")
        if until_us % block and until_us != self.duration_us:
            raise SimulationError(f"until_us must be a multiple of sampling.block_us ({block} µs) or the sequence "
                                  f"end ({self.duration_us} µs), got {until_us}")
        start = time.perf_counter()
        t_prev = self.t_us
        out = ([], [])
        while self.t_us < until_us:
            t1 = min(self.t_us + block, self.duration_us)
            self._block(self.t_us, t1, out)
            self.t_us = t1
        streams = []
        for cam in range(2):
            ev = np.concatenate(out[cam]) if out[cam] else np.empty(0, dtype=EVENT_DTYPE)
            streams.append(EventStream._wrap(ev, self.width, self.height))
        sel = (self.label_times_us > t_prev) & (self.label_times_us <= until_us)
        times = self.label_times_us[sel]
        disp = np.empty((times.size, self.height, self.width), dtype=np.float32)
        depth = np.empty_like(disp)
        for n, t in enumerate(times):
            sample = self._sample if (self.source.is_static and self._sample is not None) else None
            depth[n], disp[n] = self.source.ground_truth(t * 1e-6, sample)
        fsel = (self.frame_times_us > t_prev) & (self.frame_times_us <= until_us)
        fidx = np.flatnonzero(fsel)
        frames = [np.stack([self._finish_frame(cam, int(k)) for k in fidx]) if fidx.size else
                  np.empty((0, self.height, self.width), dtype=np.uint8) for cam in range(2)]
        self.stats["wall_s"] += time.perf_counter() - start
        return SimulationChunk(streams[0], streams[1], times, disp, depth, self.frame_times_us[fsel],
                               frames[0], frames[1])

    def chunks(self, chunk_us: int):
        """Yield :class:`SimulationChunk` s of ``chunk_us`` (a multiple of the block) until the end."""
        block = self.settings.sampling.block_us
        if not isinstance(chunk_us, (int, np.integer)) or chunk_us <= 0 or chunk_us % block:
            raise SimulationError(f"chunk_us must be a positive multiple of sampling.block_us ({block} µs), "
                                  f"got {chunk_us!r}")
        while self.t_us < self.duration_us:
            yield self.run(min(self.t_us + int(chunk_us), self.duration_us))

    def summary(self) -> dict:
        """Event rates, internal sample rate, arbiter drops and delays so far."""
        dur = max(self.t_us * 1e-6, 1e-12)
        st = dict(self.stats)
        st.update({
            "simulated_s": self.t_us * 1e-6,
            "renders": int(self.source.n_renders),
            "geometry_rate_hz": self.stats["geometry_samples"] / dur,
            "step_rate_hz": self.stats["steps"] / dur,
        })
        for name, cam in zip(("left", "right"), self.cameras):
            st[f"{name}_events"] = int(cam.n_events)
            st[f"{name}_events_per_s"] = cam.n_events / dur
            st[f"{name}_dropped"] = int(cam.dropped)
            st[f"{name}_delayed"] = int(cam.delayed)
            st[f"{name}_max_delay_us"] = cam.max_delay_s * 1e6
        return st


def _motion_meta(motion) -> dict:
    return {"velocity_mps": list(motion.velocity_mps), "angular_velocity_rps": list(motion.angular_velocity_rps),
            "vibration_m": list(motion.vibration_m), "vibration_hz": motion.vibration_hz}


def simulation_meta(settings: SimulationSettings, *, source_name: str | None = None, scene=None) -> dict:
    """``meta.json`` content: seed, preset, light, motion and speeds, projector, camera and sampling settings."""
    pj = settings.projector
    speeds = {}
    if scene is not None:
        speeds = {"camera_motion": _motion_meta(scene.camera_motion), "ambient": scene.ambient,
                  "objects": [{"kind": o.kind, "position_m": list(o.position_m), **_motion_meta(o.motion)}
                              for o in scene.objects]}
    return {
        "generator": "hybridstereo.sim",
        "preset": source_name or settings.preset,
        "seed": settings.seed,
        "light": settings.light,
        "motion": settings.motion,
        "duration_s": settings.duration_s,
        "label_rate_hz": settings.label_rate_hz,
        "projector": "on" if pj.enabled else "off",
        "projector_frequency_hz": pj.f_mod_hz,
        "rectified": not settings.rig.is_distorted,
        "scene": speeds,
        "settings": settings.to_dict(),
    }


def simulate_sequence(settings: SimulationSettings, *, chunk_us: int | None = None, source=None) -> SimulationResult:
    """Simulate a whole sequence in memory.

    Parameters
    ----------
    settings : SimulationSettings
    chunk_us : int, optional
        Simulate in pieces of this length (multiple of ``settings.sampling.block_us``); the
        result is bit-identical to one piece.
    source : optional
        A view source (e.g. :func:`stereo_pair_source`); default ray-casts the preset.

    Returns
    -------
    SimulationResult
        ``left``/``right`` events, left-view ``disparity`` / ``depth_m`` ``[N, H, W]`` at
        ``label_times_us``, APS frames, the ideal ``calibration``, ``meta`` and ``stats``.
    """
    sim = Simulator(settings, source=source)
    pieces = list(sim.chunks(chunk_us if chunk_us is not None else max(sim.duration_us, 1) +
                             (-sim.duration_us) % settings.sampling.block_us))
    def cat(name, dtype):
        arrays = [getattr(p, name) for p in pieces]
        return np.concatenate(arrays) if arrays else np.empty((0,), dtype=dtype)

    left = EventStream._wrap(np.concatenate([p.left.events for p in pieces]), sim.width, sim.height)
    right = EventStream._wrap(np.concatenate([p.right.events for p in pieces]), sim.width, sim.height)
    return SimulationResult(
        left=left, right=right, label_times_us=cat("label_times_us", np.int64), disparity=cat("disparity", np.float32),
        depth_m=cat("depth_m", np.float32), frame_times_us=cat("frame_times_us", np.int64),
        frames_left=cat("frames_left", np.uint8), frames_right=cat("frames_right", np.uint8),
        calibration=ideal_calibration(settings), meta=simulation_meta(
            settings, source_name=getattr(source, "name", None), scene=getattr(sim.source, "scene", None)),
        stats=sim.summary())
