"""Scenes: textured planes, boxes, spheres and heightfields placed by poses, with motion.

World frame = the left camera's frame at t = 0 (OpenCV axes: x right, y down, z forward),
lengths in metres, angles in radians, velocities in m/s and rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._errors import ShapeError, SimulationError

#: Named scenes understood by :func:`build_scene` and ``hybridstereo simulate --preset``.
PRESETS = ("indoor", "outdoor", "high-speed", "static", "texture-less")
#: Motion used when ``SimulationSettings.from_preset`` gets none.
PRESET_DEFAULT_MOTION = {"indoor": "slow", "outdoor": "slow", "high-speed": "fast", "static": "static",
                         "texture-less": "slow"}
#: Normal ambient irradiance of each preset (relative units; 1 = lit room).
PRESET_AMBIENT = {"indoor": 1.0, "outdoor": 6.0, "high-speed": 1.0, "static": 1.0, "texture-less": 1.0}

KIND_PLANE, KIND_BOX, KIND_SPHERE, KIND_HEIGHTFIELD = 0, 1, 2, 3
_KINDS = {"plane": KIND_PLANE, "box": KIND_BOX, "sphere": KIND_SPHERE, "heightfield": KIND_HEIGHTFIELD}
_TEXTURE_SIZE = 256
_SKIMAGE_TEXTURES = ("brick", "grass", "gravel", "camera", "moon", "coins", "text", "page", "cell")


def rotation_matrix(rotvec) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis × angle in radians), Rodrigues' formula.

    Returns
    -------
    R : ndarray, shape (3, 3)
    """
    r = np.asarray(rotvec, dtype=np.float64)
    if r.shape != (3,):
        raise ShapeError(f"rotvec: expected shape (3,), found {r.shape}")
    theta = float(np.linalg.norm(r))
    if theta < 1e-15:
        return np.eye(3)
    k = r / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * (K @ K)


def _vec3(name: str, value) -> np.ndarray:
    arr = np.array(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise SimulationError(f"{name} must be three finite numbers, got {value!r}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class Texture:
    """Albedo image tiled over a surface.

    Parameters
    ----------
    image : ndarray, shape (h, w), float32
        Albedo in [0, 1]; sampled bilinearly and repeated.
    size_m : (float, float)
        Size in metres of one repeat along the surface's u and v directions.
    """

    image: np.ndarray
    size_m: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self):
        img = np.asarray(self.image, dtype=np.float32)
        if img.ndim != 2 or min(img.shape) < 2:
            raise ShapeError(f"Texture.image: expected [h, w] with h, w ≥ 2, found shape {img.shape}")
        if not np.all(np.isfinite(img)) or img.min() < 0 or img.max() > 1:
            raise SimulationError("Texture.image: albedo must be finite and within [0, 1]")
        img = np.ascontiguousarray(img).copy()
        img.flags.writeable = False
        object.__setattr__(self, "image", img)
        size = tuple(float(s) for s in self.size_m)
        if len(size) != 2 or not all(s > 0 and math.isfinite(s) for s in size):
            raise SimulationError(f"Texture.size_m must be two positive lengths, got {self.size_m!r}")
        object.__setattr__(self, "size_m", size)

    @classmethod
    def constant(cls, albedo: float) -> "Texture":
        """A texture-less surface (uniform albedo): passive stereo has nothing to match there."""
        if not 0 <= albedo <= 1:
            raise SimulationError(f"albedo must be in [0, 1], got {albedo!r}")
        return cls(np.full((2, 2), albedo, dtype=np.float32), (1.0, 1.0))

    @classmethod
    def noise(cls, rng=None, *, size_m: float = 0.5, contrast: float = 0.7, mean: float = 0.5,
              octaves: int = 4) -> "Texture":
        """Procedural multi-octave smooth noise (seamless: built by periodic Fourier filtering)."""
        from scipy.ndimage import fourier_gaussian

        rng = np.random.default_rng(rng)
        n = _TEXTURE_SIZE
        img = np.zeros((n, n))
        for o in range(octaves):
            sigma = n / (4.0 * 2 ** o)
            white = rng.standard_normal((n, n))
            layer = np.real(np.fft.ifft2(fourier_gaussian(np.fft.fft2(white), sigma)))
            img += layer / (layer.std() + 1e-12) * 0.6 ** o
        img = (img - img.mean()) / (img.std() + 1e-12)
        img = np.clip(mean + contrast * 0.25 * img, 0.02, 0.98)
        return cls(img.astype(np.float32), (size_m, size_m))

    @classmethod
    def image_texture(cls, name: str, *, size_m: float = 0.5, contrast: float = 1.0) -> "Texture":
        """A grey image from :mod:`skimage.data` (bundled ones: brick, grass, gravel, camera, ...)."""
        import skimage.data
        from skimage.transform import resize

        if name not in _SKIMAGE_TEXTURES:
            raise SimulationError(f"image texture name must be one of {_SKIMAGE_TEXTURES}, got {name!r}")
        img = np.asarray(getattr(skimage.data, name)(), dtype=np.float64)
        if img.ndim == 3:
            img = img[..., :3].mean(axis=2)
        img = resize(img / 255.0, (_TEXTURE_SIZE, _TEXTURE_SIZE), anti_aliasing=True)
        img = np.clip(0.5 + contrast * (img - img.mean()), 0.03, 0.97) * 0.9 + 0.05
        return cls(img.astype(np.float32), (size_m, size_m))


@dataclass(frozen=True, eq=False)
class Motion:
    """Rigid motion about a pose: constant velocity, constant rotation rate and vibration.

    position(t) = p0 + velocity_mps·t + vibration_m·sin(2π·vibration_hz·t);
    rotation(t) = R(angular_velocity_rps·t) · R0 (angular velocity in world axes, about the centre).
    """

    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_velocity_rps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_hz: float = 0.0

    def __post_init__(self):
        for name in ("velocity_mps", "angular_velocity_rps", "vibration_m"):
            object.__setattr__(self, name, tuple(_vec3(f"Motion.{name}", getattr(self, name))))
        if not (math.isfinite(self.vibration_hz) and self.vibration_hz >= 0):
            raise SimulationError(f"Motion.vibration_hz must be ≥ 0, got {self.vibration_hz!r}")

    @property
    def is_static(self) -> bool:
        return not (any(self.velocity_mps) or any(self.angular_velocity_rps)
                    or (any(self.vibration_m) and self.vibration_hz > 0))

    def apply(self, R0: np.ndarray, p0: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose at ``t_s``: (R object→world, position) after moving from (R0, p0)."""
        if self.is_static:
            return R0, p0
        R = rotation_matrix(np.asarray(self.angular_velocity_rps) * t_s) @ R0
        p = p0 + np.asarray(self.velocity_mps) * t_s
        if self.vibration_hz > 0:
            p = p + np.asarray(self.vibration_m) * math.sin(2 * math.pi * self.vibration_hz * t_s)
        return R, p


@dataclass(frozen=True, eq=False)
class SceneObject:
    """A textured primitive placed by a pose.

    Parameters
    ----------
    kind : {"plane", "box", "sphere", "heightfield"}
        ``plane``: rectangle ``size_m[0] × size_m[1]`` in its local xy plane (normal +z);
        ``box``: full edge lengths ``size_m``; ``sphere``: radius ``size_m[0]``;
        ``heightfield``: local ``z = heights(x, y)`` over ``size_m[0] × size_m[1]``.
    position_m : (3,) float
        Centre in the world frame at t = 0.
    rotvec : (3,) float
        Orientation (object → world) as a rotation vector (radians).
    texture : Texture
    motion : Motion
    heights_m : ndarray, shape (h, w), optional
        Heightfield samples in metres (``heightfield`` only).
    """

    kind: str
    size_m: tuple[float, float, float]
    position_m: tuple[float, float, float]
    texture: Texture
    rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motion: Motion = field(default_factory=Motion)
    heights_m: np.ndarray | None = None

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise SimulationError(f"SceneObject.kind must be one of {tuple(_KINDS)}, got {self.kind!r}")
        size = _vec3("SceneObject.size_m", tuple(self.size_m) + (0.0,) * (3 - len(tuple(self.size_m))))
        if size[0] <= 0 or (self.kind in ("plane", "heightfield", "box") and size[1] <= 0) or \
                (self.kind == "box" and size[2] <= 0):
            raise SimulationError(f"SceneObject.size_m must be positive for a {self.kind}, got {self.size_m!r}")
        object.__setattr__(self, "size_m", tuple(size))
        object.__setattr__(self, "position_m", tuple(_vec3("SceneObject.position_m", self.position_m)))
        object.__setattr__(self, "rotvec", tuple(_vec3("SceneObject.rotvec", self.rotvec)))
        if not isinstance(self.texture, Texture):
            raise SimulationError(f"SceneObject.texture must be a Texture, got {type(self.texture).__name__}")
        if self.kind == "heightfield":
            if self.heights_m is None:
                raise SimulationError("SceneObject.heights_m is required for a heightfield")
            h = np.asarray(self.heights_m, dtype=np.float64)
            if h.ndim != 2 or min(h.shape) < 2 or not np.all(np.isfinite(h)):
                raise ShapeError(f"SceneObject.heights_m: expected finite [h, w] with h, w ≥ 2, found {h.shape}")
            h = h.copy()
            h.flags.writeable = False
            object.__setattr__(self, "heights_m", h)
        elif self.heights_m is not None:
            raise SimulationError(f"SceneObject.heights_m is only for heightfields, not a {self.kind}")

    @property
    def kind_code(self) -> int:
        return _KINDS[self.kind]

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(R object→world, position) at ``t_s``."""
        return self.motion.apply(rotation_matrix(np.asarray(self.rotvec)), np.asarray(self.position_m), t_s)


@dataclass(frozen=True, eq=False)
class Scene:
    """Objects, ambient light and the rig's trajectory.

    Parameters
    ----------
    objects : tuple of SceneObject
    ambient : float
        Ambient irradiance (relative units) multiplying albedo.
    background_albedo : float
        Albedo of rays that hit nothing (sky / far field); such pixels have no depth.
    camera_motion : Motion
        Motion of the whole rig (cameras and projector) from the world origin.
    name : str
    """

    objects: tuple
    ambient: float = 1.0
    background_albedo: float = 0.3
    camera_motion: Motion = field(default_factory=Motion)
    name: str = "scene"

    def __post_init__(self):
        objs = tuple(self.objects)
        if not objs or not all(isinstance(o, SceneObject) for o in objs):
            raise SimulationError("Scene.objects must be a non-empty sequence of SceneObject")
        object.__setattr__(self, "objects", objs)
        if not (math.isfinite(self.ambient) and self.ambient >= 0):
            raise SimulationError(f"Scene.ambient must be ≥ 0, got {self.ambient!r}")
        if not 0 <= self.background_albedo <= 1:
            raise SimulationError(f"Scene.background_albedo must be in [0, 1], got {self.background_albedo!r}")

    @property
    def is_static(self) -> bool:
        """Nothing moves: one render serves the whole sequence."""
        return self.camera_motion.is_static and all(o.motion.is_static for o in self.objects)

    def rig_pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(R left-camera→world, left camera centre) at ``t_s``."""
        return self.camera_motion.apply(np.eye(3), np.zeros(3), t_s)


# ---------------------------------------------------------------------------------------------- presets
def _heights(rng, shape=(48, 48), amplitude_m=0.08, sigma=4.0) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    h = gaussian_filter(rng.standard_normal(shape), sigma, mode="wrap")
    return amplitude_m * h / (np.abs(h).max() + 1e-12)


def _motions(motion: str, rng, *, fast_object_mps: float) -> tuple[Motion, Motion]:
    """(camera motion, motion of the preset's moving object) for a motion condition."""
    direction = rng.normal(size=3) * np.array([1.0, 0.4, 0.5])
    direction /= np.linalg.norm(direction)
    spin = rng.normal(size=3) * np.array([0.3, 1.0, 0.2])
    spin /= np.linalg.norm(spin)
    if motion == "static":
        return Motion(), Motion()
    if motion == "slow":
        return (Motion(velocity_mps=tuple(0.06 * direction), angular_velocity_rps=tuple(0.04 * spin)),
                Motion(velocity_mps=(0.15, 0.0, 0.0), angular_velocity_rps=(0.0, 0.3, 0.0)))
    if motion == "fast":
        return (Motion(velocity_mps=tuple(0.35 * direction), angular_velocity_rps=tuple(0.3 * spin)),
                Motion(velocity_mps=(fast_object_mps, 0.0, 0.0), angular_velocity_rps=(0.0, 2.0, 1.0)))
    if motion == "vibration":
        return (Motion(vibration_m=tuple(0.0015 * direction), vibration_hz=25.0), Motion())
    raise SimulationError(f"motion must be one of ('static', 'slow', 'fast', 'vibration'), got {motion!r}")


def build_scene(preset: str, *, motion: str = "slow", light: str = "normal", seed: int = 0) -> Scene:
    """The named scene with a seed-dependent layout and the motion and light conditions applied.

    Parameters
    ----------
    preset : {"indoor", "outdoor", "high-speed", "static", "texture-less"}
        ``indoor``: a textured room with a box, a sphere and a relief wall at 0.8–3.5 m;
        ``outdoor``: bright, deep scene (1.5–20 m), sky background, the projector barely shows;
        ``high-speed``: a ball and a box crossing the view at several m/s;
        ``static``: a table-top of objects that never moves (unless motion says so);
        ``texture-less``: uniform-albedo walls and objects, where passive stereo fails.
    motion : {"static", "slow", "fast", "vibration"}
    light : {"normal", "low"}
    seed : int
    """
    from ._settings import LOW_LIGHT_FACTOR, LIGHTS

    if preset not in PRESETS:
        raise SimulationError(f"preset must be one of {PRESETS}, got {preset!r}")
    if light not in LIGHTS:
        raise SimulationError(f"light must be one of {LIGHTS}, got {light!r}")
    rng = np.random.default_rng([int(seed), 0x5CE7E])
    jit = lambda s: float(rng.uniform(-s, s))  # noqa: E731
    textured = preset != "texture-less"

    def tex(kind: str, size_m: float = 0.5) -> Texture:
        if not textured:
            return Texture.constant(float(rng.uniform(0.45, 0.8)))
        if kind == "noise":
            return Texture.noise(rng, size_m=size_m)
        return Texture.image_texture(kind, size_m=size_m)

    fast_mps = 3.0 if preset == "high-speed" else 1.2
    cam_motion, obj_motion = _motions(motion, rng, fast_object_mps=fast_mps)
    objs: list[SceneObject] = []
    background = 0.3
    if preset in ("indoor", "texture-less", "static"):
        depth = 3.2 + jit(0.4) if preset != "static" else 1.6 + jit(0.2)
        objs.append(SceneObject("plane", (12.0, 8.0), (0.0, 0.0, depth), tex("noise", 0.8)))            # back wall
        objs.append(SceneObject("plane", (12.0, 12.0), (0.0, 0.55 + jit(0.05), depth - 4.0),
                                tex("gravel" if textured else "noise", 0.6), rotvec=(math.pi / 2, 0, 0)))  # floor
        objs.append(SceneObject("plane", (8.0, 8.0), (-1.6 + jit(0.2), 0.0, depth - 2.5),
                                tex("brick", 0.7), rotvec=(0, math.pi / 2, 0)))                      # left wall
        scale = 0.5 if preset == "static" else 1.0
        objs.append(SceneObject("box", (0.35 * scale + 0.6 * scale * rng.uniform(0, 0.3),) * 3,
                                (0.45 * scale + jit(0.1), 0.12 + jit(0.05), 1.5 * scale + jit(0.2)),
                                tex("brick", 0.3), rotvec=(0.0, 0.5 + jit(0.3), 0.0),
                                motion=obj_motion if preset != "static" else Motion()))
        objs.append(SceneObject("sphere", (0.22 * scale + jit(0.03),), (-0.45 * scale + jit(0.1), 0.05 + jit(0.05),
                                1.2 * scale + jit(0.15)), tex("noise", 0.2)))
        objs.append(SceneObject("heightfield", (1.2 * scale, 0.9 * scale), (0.1 + jit(0.15), -0.35 * scale,
                                2.2 * scale + jit(0.2)), tex("grass" if textured else "noise", 0.4),
                                rotvec=(math.pi, 0.0, 0.0), heights_m=_heights(rng, amplitude_m=0.06)))
    elif preset == "outdoor":
        background = 0.55
        objs.append(SceneObject("plane", (80.0, 80.0), (0.0, 1.5, 20.0), tex("gravel", 1.5),
                                rotvec=(math.pi / 2, 0, 0)))                                           # ground
        for i in range(4):
            x, z = jit(4.0), 4.0 + i * 3.5 + jit(1.0)
            objs.append(SceneObject("box", (1.5 + jit(0.5), 3.0 + jit(1.0), 1.5), (x, 1.5 - 1.5, z),
                                    tex("brick", 1.0)))
        objs.append(SceneObject("sphere", (0.4,), (0.6 + jit(0.3), 1.1, 2.0 + jit(0.3)), tex("noise", 0.3),
                                motion=obj_motion))
        objs.append(SceneObject("heightfield", (3.0, 3.0), (-1.0 + jit(0.3), 1.45, 3.0), tex("grass", 0.5),
                                rotvec=(math.pi / 2, 0, 0), heights_m=_heights(rng, amplitude_m=0.15)))
    elif preset == "high-speed":
        objs.append(SceneObject("plane", (12.0, 8.0), (0.0, 0.0, 2.5 + jit(0.3)), tex("noise", 0.8)))
        objs.append(SceneObject("plane", (12.0, 12.0), (0.0, 0.6, -1.0), tex("gravel", 0.6),
                                rotvec=(math.pi / 2, 0, 0)))
        ball = Motion(velocity_mps=(fast_mps if motion != "static" else 0.0, 0.0, 0.0),
                      angular_velocity_rps=(0.0, 0.0, 6.0 if motion != "static" else 0.0))
        objs.append(SceneObject("sphere", (0.12,), (-0.9 + jit(0.1), 0.0 + jit(0.1), 1.1 + jit(0.1)),
                                tex("noise", 0.15), motion=ball))
        objs.append(SceneObject("box", (0.25, 0.25, 0.25), (0.3 + jit(0.1), 0.1, 1.6 + jit(0.2)),
                                tex("brick", 0.25), rotvec=(0.3, 0.4, 0.0), motion=obj_motion))
        cam_motion = Motion() if motion != "vibration" else cam_motion
    ambient = PRESET_AMBIENT[preset] * (LOW_LIGHT_FACTOR if light == "low" else 1.0)
    return Scene(tuple(objs), ambient=ambient, background_albedo=background, camera_motion=cam_motion,
                 name=preset)
