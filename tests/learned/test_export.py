"""ONNX export: the graph runs in ONNX Runtime and matches the eager model."""

import numpy as np
import onnx
import pytest
import torch

from hybridstereo import ShapeError
from hybridstereo.learned import ActiveEventNet, ActiveEventNetPlus, export_onnx

from .conftest import randomise_batchnorm, small_pair

ort = pytest.importorskip("onnxruntime")


def _run(path, left, right):
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(["disparity"], {"left": left.numpy(), "right": right.numpy()})[0]


def test_activeeventnet_onnx_parity(tmp_path):
    torch.manual_seed(0)
    model = randomise_batchnorm(ActiveEventNet(max_disp=48, reference_loop=True)).train()
    path = export_onnx(model, tmp_path / "aen.onnx", height=64, width=128)
    assert model.training  # mode restored
    ops = {node.op_type for node in onnx.load(str(path)).graph.node}
    assert "GridSample" not in ops and "Conv" in ops
    left, right = small_pair(seed=1)
    model.eval()
    with torch.no_grad():
        expected = model(left, right).numpy()
    assert np.abs(_run(path, left, right) - expected).max() < 1e-3


@pytest.mark.slow
def test_activeeventnet_plus_onnx_parity(tmp_path):
    """Slow (~30 s on a loaded 2-core CPU): ``pytest tests/learned -m slow``."""
    torch.manual_seed(1)
    model = randomise_batchnorm(ActiveEventNetPlus(max_disp=48, num_bins=2)).eval()
    path = export_onnx(model, tmp_path / "plus.onnx", height=32, width=64)
    left, right = small_pair(bins=2, height=32, width=64, seed=2)
    with torch.no_grad():
        expected = model(left, right).numpy()
    assert np.abs(_run(path, left, right) - expected).max() < 1e-3


def test_export_rejects_bad_size(tmp_path):
    with pytest.raises(ShapeError, match="height/width"):
        export_onnx(ActiveEventNet(max_disp=48), tmp_path / "x.onnx", height=60, width=128)
