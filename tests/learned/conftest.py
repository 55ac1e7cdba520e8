"""Fixtures of the learned-track tests: small inputs (64×128, max_disp 48) so every test stays fast."""

import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_intra_op_thread():
    """Run these small models on one thread: on a loaded shared CPU two OpenMP threads were ~40× slower
    (barrier spinning); one thread keeps the suite's time predictable. Results do not depend on it."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(params=["cpu"])
def device(request):
    """Device the tests run on (CUDA is added when a GPU is lent)."""
    return torch.device(request.param)


def randomise_batchnorm(model: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """Give every BatchNorm non-trivial running statistics and affine parameters (eval-mode checks)."""
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(n, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=g) + 0.5)
            m.bias.data.copy_(torch.randn(n, generator=g) * 0.1)
    return model


def small_pair(batch=1, channels=3, height=64, width=128, seed=0, bins=None):
    g = torch.Generator().manual_seed(seed)
    shape = (batch, channels, height, width) if bins is None else (batch, bins, channels, height, width)
    return torch.randn(shape, generator=g), torch.randn(shape, generator=g)
