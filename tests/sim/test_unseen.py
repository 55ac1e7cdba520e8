"""The unseen evaluation scenes: textures and layouts no training plan uses, with correct ground truth."""

import json

import numpy as np
import pytest

from hybridstereo import io
from hybridstereo.sim import (PRESETS, UNSEEN_SCENES, SimulationError, Texture, build_scene, unseen_scene,
                              write_unseen_dataset)


def _textures(scene):
    return {o.texture.image.tobytes() for o in scene.objects}


def test_unseen_scenes_use_no_training_texture():
    training = set()
    for preset in PRESETS:
        for seed in range(3):
            training |= _textures(build_scene(preset, seed=seed))
    for name in ("gravel", "brick", "grass"):
        training.add(Texture.image_texture(name, size_m=1.0).image.tobytes())
    for name in UNSEEN_SCENES:
        scene, _ = unseen_scene(name, seed=5)
        assert not (_textures(scene) & training), name
        assert scene.name == name
    a, b = unseen_scene("sliding_layers", seed=1)[0], unseen_scene("sliding_layers", seed=2)[0]
    assert a.objects[1].position_m != b.objects[1].position_m  # the seed jitters the layout
    with pytest.raises(SimulationError, match="unseen scene must be one of"):
        unseen_scene("kitchen")


def test_written_unseen_scene_has_the_disparity_of_its_wall(tmp_path):
    written = write_unseen_dataset(tmp_path, duration_s=0.1, seed=7, names=("photo_wall",), progress=False)
    assert len(written) == 1
    index = json.loads((tmp_path / "dataset.json").read_text())
    assert index["splits"]["test"] == ["photo_wall_s7"] and index["splits"]["train"] == []
    seq = io.open(written[0])
    assert seq.meta["scene"] == seq.meta["preset"] == "photo_wall"
    scene, _ = unseen_scene("photo_wall", seed=7)
    wall_z = scene.objects[0].position_m[2]
    disparity = np.asarray(seq.disparity(0))
    expected = 340.608 * 0.059428 / wall_z  # default rig: focal_px · baseline_m / depth
    assert abs(np.nanmedian(disparity[100:160, 60:160]) - expected) < 0.05
    events = seq.events("left", 0, int(seq.label_times_us[0]))
    assert len(events) > 1000  # the projector makes events on the wall
    assert write_unseen_dataset(tmp_path, duration_s=0.1, seed=7, names=("photo_wall",), progress=False) == []
