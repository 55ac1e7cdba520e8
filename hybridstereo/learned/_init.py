"""Identity initialisation: an untrained network starts as winner-take-all on its own cost volume.

With PyTorch's default initialisation the 26 residual feature blocks, the refinement, the three
hourglasses and the heads are random maps of the disparity channels, and the networks do not learn
to match within a CPU budget (measured on curriculum scenes, 64×128, max_disp 48, batch 4: after
300 steps ActiveEventNet answers about one constant, above the floor of one constant disparity).
:func:`identity_init` changes only initial values, not the architecture:

- every residual branch (MBV1, MBV2 with a skip) ends in a BatchNorm whose scale is 0, so each block
  starts as its skip ("zero-γ", Goyal et al. 2017);
- each hourglass's two ConvTranspose BatchNorms start with scale 0, so an hourglass starts as the
  ReLU of its (identity) skip block, i.e. as the identity on its non-negative input;
- both 3×3 convolutions of every head start as Dirac kernels (plane d → plane d);
- a temporal fusion with a skip (``residual=True``) starts with a zero projection, so it passes the
  reference bin's volume through unchanged.

Then the last stage's soft-argmin reads the cost volume itself (up to per-plane BatchNorm scaling),
and training improves from a matching answer instead of having to discover one. Measured with the
same probe: 6.2 px at step 150 (floor 8.0), where the default initialisation stays at about 10 px.
"""

from __future__ import annotations

from torch import nn

from ._aggregation import Heads, Hourglass
from ._blocks import MBV1, MBV2, StandardV1, StandardV2
from ._temporal import TemporalFusion

INITS = ("identity", "default")


def _last_batch_norm(sequence: nn.Sequential) -> nn.BatchNorm2d:
    return [m for m in sequence if isinstance(m, nn.BatchNorm2d)][-1]


def identity_init(model: nn.Module) -> nn.Module:
    """Re-initialise ``model``'s residual blocks, hourglasses and heads in place (see module); returns it."""
    for module in model.modules():
        if isinstance(module, (MBV1, StandardV1)) or (isinstance(module, (MBV2, StandardV2)) and module.residual):
            nn.init.zeros_(_last_batch_norm(module.conv).weight)
        elif isinstance(module, Hourglass):
            for up in module.up:
                nn.init.zeros_(_last_batch_norm(up).weight)
        elif isinstance(module, Heads):
            for head in module.classifiers:
                for conv in (m for m in head if isinstance(m, nn.Conv2d)):
                    nn.init.dirac_(conv.weight)
        elif isinstance(module, TemporalFusion) and module.residual:
            nn.init.zeros_(module.project.weight)
            nn.init.zeros_(module.project.bias)
    return model
