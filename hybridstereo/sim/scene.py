"""Scenes of the simulator: textured primitives placed by poses, motion, and the named presets."""

from ._scene import (PRESET_AMBIENT, PRESET_DEFAULT_MOTION, PRESETS, Motion, Scene, SceneObject, Texture, build_scene,
                     rotation_matrix)

__all__ = ["PRESETS", "PRESET_AMBIENT", "PRESET_DEFAULT_MOTION", "Motion", "Scene", "SceneObject", "Texture",
           "build_scene", "rotation_matrix"]
