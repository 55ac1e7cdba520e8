"""Typed errors shared by every area of hybridstereo."""

from __future__ import annotations


class EventFormatError(ValueError):
    """Events that do not fit the convention of DESIGN §2.

    The message names the source (file or argument), the field and the first
    offending index, and says how to fix it where possible.
    """


class ShapeError(ValueError):
    """An array argument whose shape, dtype or rank is not the expected one."""


def check_image_stack(name: str, array, *, ndim=(2, 3)):
    """Return ``array`` as a NumPy array after checking its rank.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    array : array_like
        ``[H, W]`` or ``[N, H, W]`` array.
    ndim : tuple of int
        Accepted ranks.
    """
    import numpy as np

    arr = np.asarray(array)
    if arr.ndim not in ndim:
        raise ShapeError(
            f"{name}: expected an array of rank {' or '.join(map(str, ndim))} "
            f"([H, W] or [N, H, W]), found shape {arr.shape}"
        )
    return arr
