"""The seeded network's per-bin features, kept between :func:`predict` calls.

The features of one bin pair depend on that pair and the weights only (eval mode), and the windows of
consecutive labels share T − 1 of their T bins: a live pipeline asking for one map per label, or one call
over labels one bin apart, would compute each bin's features T times. :func:`predict` keeps the features
of each network's last few bin pairs and computes only the bins it has not seen.

A bin pair is recognised by exact equality of its input images (a strided fingerprint first, then
``torch.equal``), never by its time or a hash, so a different recording cannot reuse them. The cache
belongs to one network object, one runtime, one precision and one device; a change to the weights (any parameter or
buffer no longer equal to what :func:`~._snapshot.weights_version` last saw) empties it. Memory is bounded: ``capacity`` entries of one bin
pair's inputs ``2 × [C, H, W]`` and features ``2 × [32, H'/4, W'/4]`` (346×260, T = 3: 6 entries ≈ 22 MB).
"""

from __future__ import annotations

import weakref
from collections import OrderedDict

import torch

from ._snapshot import weights_version

_caches: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # network → {(runtime, precision, device): cache}


def _fingerprint(x: torch.Tensor) -> tuple:
    """Cheap summary of a bin image; equal images have equal fingerprints (exact equality decides)."""
    flat = x.reshape(-1)
    return tuple(x.shape), float(flat[:: max(1, flat.numel() // 4096)].double().sum())


class BinFeatureCache:
    """Features of recently seen bin pairs, least recently used dropped first.

    Parameters
    ----------
    capacity : int
        Bin pairs kept (:func:`bin_feature_cache` gives 2 · T: a window and the next one's overlap).
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._entries: OrderedDict = OrderedDict()  # key → (left, right, features)
        self._version: int | None = None  # weights_version of the network the entries were computed with
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def follow_weights(self, net: torch.nn.Module) -> None:
        """Empty the cache if ``net``'s weights differ from those its entries were computed with."""
        version = weights_version(net)
        if version != self._version:
            self._entries.clear()
            self._version = version

    def get(self, left: torch.Tensor, right: torch.Tensor):
        """The features stored for the bin pair ``left``, ``right`` ``[C, H, W]``, or None."""
        key = (_fingerprint(left), _fingerprint(right))
        entry = self._entries.get(key)
        if entry is not None and torch.equal(entry[0], left) and torch.equal(entry[1], right):
            self._entries.move_to_end(key)
            self.hits += 1
            return entry[2]
        self.misses += 1
        return None

    def put(self, left: torch.Tensor, right: torch.Tensor, features) -> None:
        """Store ``features`` for the bin pair (copies of the inputs are kept to compare with later; a pair
        with the same fingerprint is replaced)."""
        key = (_fingerprint(left), _fingerprint(right))
        self._entries.pop(key, None)
        self._entries[key] = (left.clone(), right.clone(), features)
        while len(self._entries) > self.capacity:
            self._entries.popitem(last=False)


def bin_feature_cache(net, runtime: str, precision: str, device="cpu") -> BinFeatureCache:
    """The cache of ``net`` for one runtime, precision and device (created empty; at most 2 · T bin pairs)."""
    per_net = _caches.setdefault(net, {})
    key = (runtime, precision, str(torch.device(device)))
    if key not in per_net:
        per_net[key] = BinFeatureCache(2 * net.settings.num_bins)
    cache = per_net[key]
    cache.follow_weights(net)
    return cache


def clear_feature_cache(model=None) -> None:
    """Forget the bin features :func:`predict` keeps for ``model`` (a network instance), or for every network.

    For measurements that must compute every bin (``benchmarks/seeded.py``) and to free the memory early;
    answers do not depend on it.
    """
    if model is None:
        _caches.clear()
    else:
        _caches.pop(model, None)


__all__ = ["BinFeatureCache", "bin_feature_cache", "clear_feature_cache"]
