"""Scenes the training never sees: other textures, layered motion, strong slant, unused seeds.

The training data (:class:`DatasetPlan`, the curriculum) draws on five presets whose surfaces carry
procedural noise and three :mod:`skimage.data` images (gravel, brick, grass). The scenes here use the
other bundled images (camera, moon, coins, text, page, cell) and layouts no preset builds: fronto-parallel
layers sliding past each other at different speeds, a plane slanted by 65°, a photograph on a wall. They
measure how far a method generalises beyond its training distribution (issue "evaluation beyond the
training distribution"); :func:`write_unseen_dataset` writes them as a test-only dataset that
``hybridstereo eval --data DIR --split test`` reads.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .._atomic import atomic_output
from ._camera import philox
from ._dataset import write_sequence
from ._errors import SimulationError
from ._projector import make_dot_pattern
from ._render import RaycastSource
from ._scene import Motion, Scene, SceneObject, Texture
from ._settings import LOW_LIGHT_FACTOR, SimulationSettings
from ._simulate import _PATTERN_STREAM  # the projector pattern's Philox stream, as the simulator draws it

#: Names of the unseen scenes, in the order :func:`write_unseen_dataset` writes them.
UNSEEN_SCENES = ("photo_wall", "sliding_layers", "slanted_cells", "dark_pages_static", "coins_fast")


def unseen_scene(name: str, *, seed: int = 0) -> tuple[Scene, dict]:
    """The named unseen scene and its conditions (``motion``, ``light`` for :class:`SimulationSettings`).

    Every layout is jittered by ``seed`` (a few cm, a few degrees), so several seeds give several scenes.
    Depths stay within 0.6–4 m (disparities ≈ 5–34 px on the default rig).
    """
    if name not in UNSEEN_SCENES:
        raise SimulationError(f"unseen scene must be one of {UNSEEN_SCENES}, got {name!r}")
    rng = np.random.default_rng([int(seed), 0x0D5EE])
    jit = lambda s: float(rng.uniform(-s, s))  # noqa: E731
    img = Texture.image_texture
    if name == "photo_wall":  # a photograph on a wall, a slanted poster beside it; the rig pans slowly
        objs = (SceneObject("plane", (3.0, 2.2), (0.0, 0.0, 2.4 + jit(0.2)), img("camera", size_m=1.2)),
                SceneObject("plane", (0.9, 0.9), (0.55 + jit(0.05), 0.1, 1.4 + jit(0.1)), img("moon", size_m=0.9),
                            rotvec=(0.0, 0.6 + jit(0.1), 0.0)))
        return Scene(objs, camera_motion=Motion(velocity_mps=(0.08, 0.01, 0.0)), name=name), \
            {"motion": "slow", "light": "normal"}
    if name == "sliding_layers":  # three textured layers at 0.9 / 1.6 / 3.2 m moving sideways at their own speeds
        objs = (SceneObject("plane", (8.0, 6.0), (0.0, 0.0, 3.2 + jit(0.2)), img("page", size_m=1.5)),
                SceneObject("plane", (0.9, 1.4), (-0.35 + jit(0.05), 0.0, 1.6 + jit(0.1)), img("text", size_m=0.6),
                            motion=Motion(velocity_mps=(0.4, 0.0, 0.0))),
                SceneObject("plane", (0.35, 0.5), (0.2 + jit(0.05), 0.05, 0.9 + jit(0.05)), img("coins", size_m=0.4),
                            motion=Motion(velocity_mps=(-0.3, 0.0, 0.0))))
        return Scene(objs, name=name), {"motion": "slow", "light": "normal"}
    if name == "slanted_cells":  # a floor-like plane slanted by 65°: disparity changes along every column
        objs = (SceneObject("plane", (6.0, 8.0), (0.0, 0.3, 2.2), img("cell", size_m=0.8),
                            rotvec=(math.radians(65 + jit(5)), 0.0, 0.0)),
                SceneObject("plane", (8.0, 6.0), (0.0, 0.0, 4.0), img("moon", size_m=2.0)))
        return Scene(objs, camera_motion=Motion(vibration_m=(0.002, 0.001, 0.0), vibration_hz=20.0), name=name), \
            {"motion": "vibration", "light": "normal"}
    if name == "dark_pages_static":  # low light, nothing moves: only the projector makes events
        objs = (SceneObject("plane", (6.0, 4.0), (0.0, 0.0, 2.0 + jit(0.2)), img("page", size_m=1.0)),
                SceneObject("box", (0.4, 0.4, 0.4), (-0.3 + jit(0.05), 0.1, 1.1 + jit(0.1)), img("text", size_m=0.4),
                            rotvec=(0.0, 0.7 + jit(0.2), 0.0)),
                SceneObject("sphere", (0.18,), (0.35 + jit(0.05), 0.0, 0.8 + jit(0.05)), img("coins", size_m=0.3)))
        return Scene(objs, ambient=LOW_LIGHT_FACTOR, name=name), {"motion": "static", "light": "low"}
    # coins_fast: a coin-textured ball crossing a moon backdrop at 2.5 m/s
    objs = (SceneObject("plane", (8.0, 6.0), (0.0, 0.0, 2.8 + jit(0.2)), img("moon", size_m=1.5)),
            SceneObject("sphere", (0.15,), (-0.8, 0.0 + jit(0.05), 1.0 + jit(0.1)), img("coins", size_m=0.3),
                        motion=Motion(velocity_mps=(2.5, 0.0, 0.0), angular_velocity_rps=(0.0, 0.0, 5.0))))
    return Scene(objs, name=name), {"motion": "fast", "light": "normal"}


def unseen_settings(name: str, *, seed: int = 0, duration_s: float = 1.0, projector: bool = True
                    ) -> tuple[SimulationSettings, RaycastSource]:
    """Simulation settings and the ray-cast view source of an unseen scene (for :func:`write_sequence`)."""
    scene, conditions = unseen_scene(name, seed=seed)
    settings = SimulationSettings.from_preset("indoor", duration_s=duration_s, projector=projector, seed=seed,
                                              **conditions)
    pattern = make_dot_pattern(settings.projector, philox(settings.seed, 0, _PATTERN_STREAM))
    return settings, RaycastSource(scene, settings.rig, settings.projector, pattern)


def write_unseen_dataset(out_dir, *, duration_s: float = 1.0, seed: int = 1_000_003, names=UNSEEN_SCENES,
                         progress: bool = True) -> list[str]:
    """Write the unseen scenes as the test split of ``out_dir`` (``test/<name>_s<seed>/``; resumable).

    ``seed`` defaults to one that no plan of this project draws from (plans draw 31-bit seeds from
    their own generator; this is fixed and documented). Returns the sequence folders written now.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan = {"generator": "hybridstereo.sim.unseen", "duration_s": float(duration_s), "seed": int(seed),
            "scenes": list(names)}
    folders = [f"{name}_s{seed}" for name in names]
    with atomic_output(out / "dataset.json", overwrite=True) as tmp:
        tmp.write_text(json.dumps({"generator": "hybridstereo.sim.unseen", "plan": plan,
                                   "splits": {"train": [], "val": [], "test": folders},
                                   "note": "scenes no training plan uses: evaluation only"}, indent=2))
    written = []
    for name, folder in tqdm(list(zip(names, folders)), desc="unseen scenes", unit="seq", disable=not progress):
        seq_dir = out / "test" / folder
        if (seq_dir / "meta.json").is_file():
            continue
        settings, source = unseen_settings(name, seed=seed, duration_s=duration_s)
        write_sequence(settings, seq_dir, source=source,
                       extra_meta={"split": "test", "use": "test only", "scene": name, "preset": name})
        written.append(str(seq_dir))
    return written
