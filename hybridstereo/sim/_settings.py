"""Frozen settings of the simulator: rig, projector, event camera, sampling and the whole run.

Irradiance is in relative units: 1.0 is the ambient level of a normally lit room
(``light="normal"``); ``light="low"`` scales the ambient light of a preset by
:data:`LOW_LIGHT_FACTOR`. Projector power is the irradiance a dot's centre gives on
a surface facing the projector at 1 m.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ._errors import SimulationError

LIGHTS = ("normal", "low")
MOTIONS = ("static", "slow", "fast", "vibration")
MODULATIONS = ("square", "sine")
#: Ambient scale of ``light="low"`` relative to the preset's normal ambient light.
LOW_LIGHT_FACTOR = 0.03


def _positive(name: str, value, *, allow_zero: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise SimulationError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} finite number, "
                              f"got {value!r}")


def _choice(name: str, value, choices) -> None:
    if value not in choices:
        raise SimulationError(f"{name} must be one of {choices}, got {value!r}")


def _triple(name: str, value) -> tuple[float, float, float]:
    try:
        out = tuple(float(v) for v in value)
    except TypeError as exc:
        raise SimulationError(f"{name} must be three numbers, got {value!r}") from exc
    if len(out) != 3 or not all(math.isfinite(v) for v in out):
        raise SimulationError(f"{name} must be three finite numbers, got {value!r}")
    return out


@dataclass(frozen=True)
class RigSettings:
    """Two parallel pinhole cameras, optionally with lens distortion; the right one sits ``baseline_m``
    along the left camera's +x.

    Without distortion (the default) the rig is rectified: events, frames and labels share one
    pixel grid. With distortion, events, APS frames and every per-pixel quantity are in each
    camera's raw (distorted) sensor coordinates, as a real camera gives them, while the ground
    truth (disparity, depth) stays in the rectified frame, i.e. the undistorted pinhole cameras
    with the same ``focal_px`` and principal point; the recorded calibration
    (:func:`~hybridstereo.sim.ideal_calibration`) carries the coefficients, so
    :class:`~hybridstereo.geometry.StereoRectifier` maps raw events onto that frame.

    Parameters
    ----------
    width, height : int
        Sensor size in pixels (DAVIS346: 346 × 260).
    focal_px : float
        Focal length of both cameras in pixels; principal point at the centre.
    baseline_m : float
        Distance between the optical centres (m).
    distortion_left, distortion_right : tuple of float, optional
        OpenCV radial-tangential coefficients ``(k1, k2, p1, p2[, k3])`` of each lens (normalised
        image coordinates; stored as five values, k3 = 0 when four are given). ``None``
        (default) or all zeros: an ideal pinhole, bit-identical to a rig without the field.
        The distortion must be one-to-one over the sensor (e.g. ``k1 = -0.3, k2 = 0.1``, a
        fairly strong barrel lens, is fine; ``k1 = -2`` folds the image and is refused).
    """

    width: int = 346
    height: int = 260
    focal_px: float = 340.608
    baseline_m: float = 0.059428
    distortion_left: tuple[float, ...] | None = None
    distortion_right: tuple[float, ...] | None = None

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 2 <= v <= 4096:
                raise SimulationError(f"RigSettings.{name} must be an integer in [2, 4096], got {v!r}")
        _positive("RigSettings.focal_px", self.focal_px)
        _positive("RigSettings.baseline_m", self.baseline_m)
        from ._lens import check_distortion

        for name in ("distortion_left", "distortion_right"):
            object.__setattr__(self, name, check_distortion(
                f"RigSettings.{name}", getattr(self, name), width=self.width, height=self.height,
                focal_px=float(self.focal_px)))

    def distortion(self, camera: int) -> tuple[float, float, float, float, float]:
        """Radtan ``(k1, k2, p1, p2, k3)`` of camera 0 (left) or 1 (right); zeros for an ideal lens."""
        coeffs = (self.distortion_left, self.distortion_right)[camera]
        return coeffs if coeffs is not None else (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def is_distorted(self) -> bool:
        """True when either lens has a non-zero distortion coefficient (the events are then raw)."""
        return any(self.distortion(0)) or any(self.distortion(1))

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0


@dataclass(frozen=True)
class ProjectorSettings:
    """IR dot projector mounted on the rig.

    Parameters
    ----------
    enabled : bool
        ``False`` renders the scene with ambient light only (passive stereo).
    power : float
        Irradiance of a dot centre on a surface facing the projector at 1 m (relative units).
    fov_deg : (float, float)
        Horizontal and vertical field of view in degrees.
    n_dots : int
        Number of pseudo-random dots over the whole field of view.
    dot_sigma_deg : float
        Angular standard deviation of a Gaussian dot.
    background : float
        Fraction of ``power`` spread uniformly between dots (flood / stray light).
    modulation : {"square", "sine"}
        Square waves switch at exact edge times; sine waves are sampled adaptively.
    f_mod_hz : float
        Modulation frequency (60 Hz default, up to 20 kHz).
    duty : float
        Fraction of a square-wave period the projector is on.
    offset_m : (float, float, float)
        Projector centre in the left camera frame (x right, y down, z forward).
    yaw_deg, pitch_deg : float
        Projector orientation relative to the left camera.
    """

    enabled: bool = True
    power: float = 6.0
    fov_deg: tuple[float, float] = (91.0, 65.0)
    n_dots: int = 5000
    dot_sigma_deg: float = 0.12
    background: float = 0.02
    modulation: str = "square"
    f_mod_hz: float = 60.0
    duty: float = 0.5
    offset_m: tuple[float, float, float] = (0.0297, 0.0, 0.0)
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise SimulationError(f"ProjectorSettings.enabled must be a bool, got {self.enabled!r}")
        _positive("ProjectorSettings.power", self.power, allow_zero=True)
        fov = tuple(float(v) for v in self.fov_deg)
        if len(fov) != 2 or not all(0 < v < 170 for v in fov):
            raise SimulationError(f"ProjectorSettings.fov_deg must be two angles in (0, 170), got {self.fov_deg!r}")
        object.__setattr__(self, "fov_deg", fov)
        if not isinstance(self.n_dots, int) or not 1 <= self.n_dots <= 2_000_000:
            raise SimulationError(f"ProjectorSettings.n_dots must be an integer in [1, 2e6], got {self.n_dots!r}")
        _positive("ProjectorSettings.dot_sigma_deg", self.dot_sigma_deg)
        _positive("ProjectorSettings.background", self.background, allow_zero=True)
        _choice("ProjectorSettings.modulation", self.modulation, MODULATIONS)
        _positive("ProjectorSettings.f_mod_hz", self.f_mod_hz)
        if self.f_mod_hz > 20_000:
            raise SimulationError(f"ProjectorSettings.f_mod_hz must be at most 20 kHz, got {self.f_mod_hz}")
        if not 0 < self.duty < 1:
            raise SimulationError(f"ProjectorSettings.duty must be in (0, 1), got {self.duty!r}")
        object.__setattr__(self, "offset_m", _triple("ProjectorSettings.offset_m", self.offset_m))


@dataclass(frozen=True)
class EventCameraSettings:
    """DAVIS-style event pixel model (DESIGN §5).

    Parameters
    ----------
    contrast_threshold : float
        Mean ON/OFF threshold C on log intensity.
    threshold_sigma : float
        Per-pixel standard deviation of the thresholds (mismatch).
    refractory_us : float
        Dead time after an event; crossings inside it are lost (the reference follows the input).
    leak_hz : float
        Rate of leak (ON) events: the memorised level drifts down by ``C_on · leak_hz`` per second.
    shot_noise_hz : float
        Shot-noise rate per pixel at irradiance 1 (both polarities together).
    shot_noise_dark_gain : float
        Largest factor by which shot noise grows in the dark; the rate goes as
        ``shot_noise_hz · min(1/sqrt(I), shot_noise_dark_gain)``.
    photoreceptor : bool
        Model the photoreceptor low-pass filter.
    bandwidth_hz : float
        Photoreceptor cut-off at high irradiance.
    bandwidth_half_irradiance : float
        Irradiance at which the cut-off is half of ``bandwidth_hz`` (dark pixels are slow).
    log_eps : float
        ε of ``L = log(I + ε)``.
    readout_rate_hz : float
        Arbiter throughput in events/s per camera (DAVIS346 ≈ 12 M).
    max_delay_us : float
        Events that would wait longer than this in the arbiter are dropped (and counted).
    """

    contrast_threshold: float = 0.25
    threshold_sigma: float = 0.03
    refractory_us: float = 5.0
    leak_hz: float = 0.1
    shot_noise_hz: float = 1.5
    shot_noise_dark_gain: float = 4.0
    photoreceptor: bool = True
    bandwidth_hz: float = 3000.0
    bandwidth_half_irradiance: float = 0.3
    log_eps: float = 1e-3
    readout_rate_hz: float = 12e6
    max_delay_us: float = 1000.0

    def __post_init__(self):
        _positive("EventCameraSettings.contrast_threshold", self.contrast_threshold)
        _positive("EventCameraSettings.threshold_sigma", self.threshold_sigma, allow_zero=True)
        if self.threshold_sigma > 0.5 * self.contrast_threshold:
            raise SimulationError("EventCameraSettings.threshold_sigma must be at most half the contrast "
                                  f"threshold ({self.contrast_threshold}), got {self.threshold_sigma}")
        for name in ("refractory_us", "leak_hz", "shot_noise_hz"):
            _positive(f"EventCameraSettings.{name}", getattr(self, name), allow_zero=True)
        if not self.shot_noise_dark_gain >= 1:
            raise SimulationError("EventCameraSettings.shot_noise_dark_gain must be ≥ 1, "
                                  f"got {self.shot_noise_dark_gain}")
        for name in ("bandwidth_hz", "bandwidth_half_irradiance", "log_eps", "readout_rate_hz", "max_delay_us"):
            _positive(f"EventCameraSettings.{name}", getattr(self, name))


@dataclass(frozen=True)
class SamplingSettings:
    """Adaptive internal sampling of the scene.

    Time is cut into blocks of ``block_us``; a block whose log-intensity change (on either
    projector level, over pixels that keep the same surface) exceeds ``max_log_step`` × C is
    bisected, at most ``max_depth`` times. Square-wave edges are exact step times on top.
    The criterion is the ``1 − outlier_fraction`` quantile over pixels: pixels crossing a
    discontinuity (occlusion edges, shadow boundaries) jump however finely time is sampled.
    """

    block_us: int = 10_000
    max_log_step: float = 0.5
    max_depth: int = 5
    outlier_fraction: float = 1e-3

    def __post_init__(self):
        if not isinstance(self.block_us, int) or not 10 <= self.block_us <= 1_000_000:
            raise SimulationError("SamplingSettings.block_us must be an integer in [10, 1e6] µs, "
                                  f"got {self.block_us!r}")
        _positive("SamplingSettings.max_log_step", self.max_log_step)
        if not isinstance(self.max_depth, int) or not 0 <= self.max_depth <= 12:
            raise SimulationError("SamplingSettings.max_depth must be an integer in [0, 12], "
                                  f"got {self.max_depth!r}")
        if not 0 <= self.outlier_fraction < 0.5:
            raise SimulationError("SamplingSettings.outlier_fraction must be in [0, 0.5), "
                                  f"got {self.outlier_fraction!r}")


@dataclass(frozen=True)
class APSSettings:
    """DAVIS-style grey frames (off when ``rate_hz`` is 0).

    Parameters
    ----------
    rate_hz : float
        Frame rate; frame k ends its exposure at ``(k + 1) / rate_hz``.
    exposure_us : float
        Exposure time (motion blur integrates over it).
    full_well : float
        Electrons at irradiance 1 over a 10 ms exposure (sets the shot noise).
    read_noise_e : float
        Read noise in electrons.
    gain : float
        Grey level per unit irradiance (before clipping to 0–255).
    """

    rate_hz: float = 0.0
    exposure_us: float = 10_000.0
    full_well: float = 4000.0
    read_noise_e: float = 8.0
    gain: float = 160.0

    def __post_init__(self):
        _positive("APSSettings.rate_hz", self.rate_hz, allow_zero=True)
        for name in ("exposure_us", "full_well", "gain"):
            _positive(f"APSSettings.{name}", getattr(self, name))
        _positive("APSSettings.read_noise_e", self.read_noise_e, allow_zero=True)
        if self.rate_hz and self.exposure_us > 1e6 / self.rate_hz:
            raise SimulationError(f"APSSettings.exposure_us ({self.exposure_us}) exceeds the frame period "
                                  f"({1e6 / self.rate_hz:.0f} µs)")


@dataclass(frozen=True)
class SimulationSettings:
    """Everything one simulated sequence depends on.

    Build it with :meth:`from_preset`; the scene is derived from ``preset``, ``motion``,
    ``light`` and ``seed`` (see :func:`hybridstereo.sim.build_scene`).

    Parameters
    ----------
    preset : str
        Scene name, one of :data:`hybridstereo.sim.PRESETS`.
    duration_s : float
        Length of the sequence.
    seed : int
        Seeds the scene layout, the dot pattern, the pixel mismatch and every noise stream.
    light : {"normal", "low"}
    motion : {"static", "slow", "fast", "vibration"}
    label_rate_hz : float
        Ground-truth disparity rate (labels at ``k / label_rate_hz``, k ≥ 1).
    ambient_flicker : float
        Relative amplitude of mains flicker of the ambient light (0 = none).
    ambient_flicker_hz : float
        Flicker frequency (100 Hz for 50 Hz mains).
    """

    preset: str = "indoor"
    duration_s: float = 1.0
    seed: int = 0
    light: str = "normal"
    motion: str = "slow"
    label_rate_hz: float = 20.0
    ambient_flicker: float = 0.0
    ambient_flicker_hz: float = 100.0
    rig: RigSettings = field(default_factory=RigSettings)
    projector: ProjectorSettings = field(default_factory=ProjectorSettings)
    camera: EventCameraSettings = field(default_factory=EventCameraSettings)
    sampling: SamplingSettings = field(default_factory=SamplingSettings)
    aps: APSSettings = field(default_factory=APSSettings)

    def __post_init__(self):
        from ._scene import PRESETS

        _choice("SimulationSettings.preset", self.preset, PRESETS)
        _positive("SimulationSettings.duration_s", self.duration_s)
        if self.duration_s > 3600:
            raise SimulationError(f"SimulationSettings.duration_s must be at most 3600 s, got {self.duration_s}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**63:
            raise SimulationError(f"SimulationSettings.seed must be a non-negative integer, got {self.seed!r}")
        _choice("SimulationSettings.light", self.light, LIGHTS)
        _choice("SimulationSettings.motion", self.motion, MOTIONS)
        _positive("SimulationSettings.label_rate_hz", self.label_rate_hz)
        if not 0 <= self.ambient_flicker < 1:
            raise SimulationError(f"SimulationSettings.ambient_flicker must be in [0, 1), got {self.ambient_flicker!r}")
        _positive("SimulationSettings.ambient_flicker_hz", self.ambient_flicker_hz)
        for name, cls in (("rig", RigSettings), ("projector", ProjectorSettings), ("camera", EventCameraSettings),
                          ("sampling", SamplingSettings), ("aps", APSSettings)):
            if not isinstance(getattr(self, name), cls):
                raise SimulationError(f"SimulationSettings.{name} must be a {cls.__name__}, "
                                      f"got {type(getattr(self, name)).__name__}")

    @property
    def duration_us(self) -> int:
        return int(round(self.duration_s * 1e6))

    @classmethod
    def from_preset(cls, preset: str, *, duration_s: float = 1.0, projector=True, light: str = "normal",
                    motion: str | None = None, seed: int = 0, **overrides) -> "SimulationSettings":
        """Settings of a named scene under the given conditions.

        Parameters
        ----------
        preset : str
            One of :data:`hybridstereo.sim.PRESETS`.
        projector : bool or ProjectorSettings
            ``True``/``False`` switch the default projector on/off.
        motion : str, optional
            Defaults to the preset's own motion (``high-speed`` → ``"fast"``, ``static`` → ``"static"``,
            others ``"slow"``).
        **overrides
            Any other :class:`SimulationSettings` field.
        """
        from ._scene import PRESET_DEFAULT_MOTION, PRESETS

        _choice("preset", preset, PRESETS)
        if isinstance(projector, bool):
            projector = ProjectorSettings(enabled=projector)
        elif not isinstance(projector, ProjectorSettings):
            raise SimulationError(f"projector must be a bool or ProjectorSettings, got {type(projector).__name__}")
        return cls(preset=preset, duration_s=duration_s, projector=projector, light=light,
                   motion=motion if motion is not None else PRESET_DEFAULT_MOTION[preset], seed=seed, **overrides)

    def replace(self, **changes) -> "SimulationSettings":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready description (for ``meta.json``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "SimulationSettings":
        """The inverse of :meth:`to_dict` (e.g. ``meta.json``'s ``"settings"``): the same scene, bit for bit.

        Raises :class:`SimulationError` naming any unknown or missing field.
        """
        nested = {"rig": RigSettings, "projector": ProjectorSettings, "camera": EventCameraSettings,
                  "sampling": SamplingSettings, "aps": APSSettings}

        def build(kind, values: dict, where: str):
            if not isinstance(values, dict):
                raise SimulationError(f"{where} must be a mapping, got {type(values).__name__}")
            names = {f.name for f in dataclasses.fields(kind)}
            unknown = sorted(set(values) - names)
            if unknown:
                raise SimulationError(f"{where} has unknown field(s) {unknown}; {kind.__name__} has {sorted(names)}")
            fields = {}
            for name, value in values.items():
                if where == "settings" and name in nested:
                    value = build(nested[name], value, f"settings.{name}")
                elif isinstance(value, list):  # JSON turned tuples into lists
                    value = tuple(value)
                fields[name] = value
            try:
                return kind(**fields)
            except TypeError as err:
                raise SimulationError(f"{where}: {err}") from None

        return build(cls, data, "settings")
