"""Narrow a trained seeded network's U-Net to fewer channels (structured pruning), to start a cheaper one.

The refinement U-Net (:class:`._seeded._SeedUNet`) of width ``w`` has channel groups of ``w`` (full
resolution) and ``2w`` (1/2 and 1/4) channels. :func:`narrow_refinement` keeps, in every group, the
``w'`` (``2w'``) channels that matter most and slices each convolution, BatchNorm and head to them, so a
width-``w'`` network starts from what the width-``w`` one learned instead of from a zero residual
(network slimming, Liu et al. 2017). A channel's importance is the size of its output, ``|γ|`` of the
BatchNorm that makes it (the 1×1 context convolution adds its row norm where it feeds the same sum),
times the norm of the weights that read it, summed over its readers. The BatchNorm statistics of the
channels kept are those of the wide network; the channels left out shift the readers' inputs, so the
statistics should be re-estimated (training does so before every validation) and the network fine-tuned.
"""

from __future__ import annotations

import torch

from ._errors import ModelSettingsError

# conv → (the BatchNorm after it or None, its output group, its input groups in channel order);
# "image" / "context" / "head" are inputs or outputs of fixed size, never narrowed
_LAYERS = {
    "enc1.0": ("enc1.1", "a1", ("image",)),
    "enc1.3": ("enc1.4", "e1", ("a1",)),
    "enc2.0": ("enc2.1", "a2", ("e1",)),
    "enc2.3": ("enc2.4", "e2", ("a2",)),
    "enc4.0": ("enc4.1", "a4", ("e2",)),
    "enc4.3": ("enc4.4", "s4", ("a4",)),
    "context": (None, "s4", ("context",)),
    "mid.0": ("mid.1", "x4", ("s4",)),
    "dec2.0": ("dec2.1", "d2", ("x4", "e2")),
    "dec1.0": ("dec1.1", "d1", ("d2", "e1")),
    "residual": (None, "head", ("d1",)),
    "confidence": (None, "head", ("d1",)),
}
_GROUPS = ("a1", "e1", "a2", "e2", "a4", "s4", "x4", "d2", "d1")  # the narrowable channel groups
_FULL_WIDTH_GROUPS = ("a1", "e1", "d1")  # w channels; every other group has 2w
_BATCHNORM_FIELDS = ("weight", "bias", "running_mean", "running_var")


def refinement_width(tensors: dict, prefix: str = "refine.") -> int:
    """Width ``w`` of the U-Net stored under ``prefix`` (the output channels of its first convolution)."""
    key = f"{prefix}enc1.0.weight"
    if key not in tensors:
        raise ModelSettingsError(f"{key}: not in these weights (not a seeded network's refinement)")
    return int(tensors[key].shape[0])


def _group_sizes(width: int) -> dict:
    return {g: (width if g in _FULL_WIDTH_GROUPS else 2 * width) for g in _GROUPS}


def _importance(tensors: dict, prefix: str, width: int) -> dict:
    """Per narrowable group, a score ``[channels]`` (see the module docstring)."""
    sizes = _group_sizes(width)
    made = {g: torch.zeros(n, dtype=torch.float64) for g, n in sizes.items()}
    read = {g: torch.zeros(n, dtype=torch.float64) for g, n in sizes.items()}
    for conv, (norm, out_group, in_groups) in _LAYERS.items():
        weight = tensors[f"{prefix}{conv}.weight"].double()
        if out_group in made:
            made[out_group] += (tensors[f"{prefix}{norm}.weight"].double().abs() if norm is not None
                                else weight.flatten(1).norm(dim=1))
        start = 0
        for group in in_groups:
            count = sizes.get(group, weight.shape[1])  # a fixed-size input is a layer's only input
            if group in read:
                read[group] += weight[:, start:start + count].transpose(0, 1).flatten(1).norm(dim=1)
            start += count
    return {g: made[g] * read[g] for g in sizes}


def narrow_refinement(tensors: dict, width: int, prefix: str = "refine.") -> dict:
    """A copy of ``tensors`` whose U-Net under ``prefix`` is narrowed to ``width`` (see the module docstring).

    Parameters
    ----------
    tensors : dict of str → Tensor
        A seeded network's state (e.g. :func:`read_weights`' tensors); other entries are copied as they are.
    width : int
        The new width, at most the stored one (equal: an unchanged copy).
    """
    stored = refinement_width(tensors, prefix)
    if not isinstance(width, int) or isinstance(width, bool) or not 1 <= width <= stored:
        raise ModelSettingsError(f"width: expected an integer in [1, {stored}] (the stored refinement's width), "
                                 f"found {width!r}")
    out = dict(tensors)
    if width == stored:
        return out
    scores = _importance(tensors, prefix, stored)
    new_sizes = _group_sizes(width)
    keep = {g: torch.sort(torch.topk(s, new_sizes[g]).indices).values for g, s in scores.items()}
    old_sizes = _group_sizes(stored)
    for conv, (norm, out_group, in_groups) in _LAYERS.items():
        weight = tensors[f"{prefix}{conv}.weight"]
        rows = keep.get(out_group, torch.arange(weight.shape[0]))
        columns, start = [], 0
        for group in in_groups:
            count = old_sizes.get(group, weight.shape[1])
            columns.append(keep[group] + start if group in keep else torch.arange(start, start + count))
            start += count
        out[f"{prefix}{conv}.weight"] = weight[rows][:, torch.cat(columns)].clone()
        if f"{prefix}{conv}.bias" in tensors:
            out[f"{prefix}{conv}.bias"] = tensors[f"{prefix}{conv}.bias"][rows].clone()
        if norm is not None:
            for field in _BATCHNORM_FIELDS:
                out[f"{prefix}{norm}.{field}"] = tensors[f"{prefix}{norm}.{field}"][rows].clone()
    return out
