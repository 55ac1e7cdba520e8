"""``predict``: disparity maps from event streams or ready network inputs, as float32 NumPy."""

from __future__ import annotations

import contextlib
import math
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .._cpu import PRECISIONS, resolve_precision
from .._errors import ShapeError
from ._bin_cache import bin_feature_cache
from ._data import keep_torch_threads
from ._errors import MissingWeightsError, ModelSettingsError, WeightsError
from ._fusion import ActiveEventNetPlusFusion, frames_to_tensor
from ._guidance import check_guidance
from ._inference import prepare_for_inference
from ._runtime import RUNTIMES, choose_runtime, default_runtime, ineligible, onnx_network, spinning_openmp
from ._models import ActiveEventNet, ActiveEventNetPlus
from ._seeded import ActiveEventNetPlusSeeded
from ._weights import MODELS, load_weights, shipped_weights_path


def load_network(model="activeeventnet", weights=None, max_disp: int | None = None) -> torch.nn.Module:
    """The network :func:`predict` runs for ``model``/``weights`` (arguments as there).

    ``model``: ``"activeeventnet"``, ``"activeeventnet_plus"`` or ``"activeeventnet_plus_fusion"``
    (``weights=None``: its shipped weights, else a weights file) or a network instance (``weights``,
    if given, are loaded into it).
    ``max_disp``: when given, checked against the network's. Raises MissingWeightsError (with the
    command that trains them), WeightsError or ModelSettingsError.
    """
    if isinstance(model, (ActiveEventNet, ActiveEventNetPlus, ActiveEventNetPlusSeeded)):
        net = load_weights(weights, model) if weights is not None else model
    elif isinstance(model, str) and model in MODELS:
        path = shipped_weights_path(model) if weights is None else weights
        if weights is None and not path.is_file():
            raise MissingWeightsError(
                f"no shipped weights for {model!r} ({path} does not exist yet). Train them with "
                f"`hybridstereo train --model {model} --data DATASET_DIR --out RUN_DIR` (see scripts/train_{model}.sh) "
                f"and pass weights=RUN_DIR/best.safetensors, or copy that file to {path}")
        net = load_weights(path)
        if not isinstance(net, MODELS[model]):
            raise WeightsError(f"{path}: holds {type(net).__name__} weights, model={model!r} was asked for")
    else:
        raise ModelSettingsError(f"model must be one of {sorted(MODELS)} or a network instance, got {model!r}")
    if max_disp is not None and max_disp != net.settings.max_disp:
        raise WeightsError(f"max_disp={max_disp} was asked for but the network has max_disp={net.settings.max_disp}")
    return net


#: Networks predict loaded by name, prepared for inference: (model, weights file, its mtime and size,
#: max_disp, precision) → network, the 4 most recently used. Live callers that name the model get the same
#: network each call (and so its kept bin features), not a fresh load.
_LOADED: OrderedDict = OrderedDict()
_LOADED_MAX = 4


def _network_for(model, weights, max_disp, precision: str) -> torch.nn.Module:
    """The network :func:`predict` runs: ``model`` itself if it is one, else loaded and prepared, once per
    weights file state (a file rewritten in place is read again)."""
    if not isinstance(model, str) or not isinstance(weights, (str, os.PathLike, type(None))):
        net = load_network(model, weights, max_disp)
        return net if net is model else prepare_for_inference(net, precision)
    path = Path(shipped_weights_path(model) if weights is None and model in MODELS else weights or "")
    try:
        stat = path.stat()
    except OSError:  # missing or unreadable: load_network raises the error that says so
        return prepare_for_inference(load_network(model, weights, max_disp), precision)
    key = (model, str(path.resolve()), stat.st_mtime_ns, stat.st_size, max_disp, precision)
    if key not in _LOADED:
        _LOADED[key] = prepare_for_inference(load_network(model, weights, max_disp), precision)
        while len(_LOADED) > _LOADED_MAX:
            _LOADED.popitem(last=False)
    _LOADED.move_to_end(key)
    return _LOADED[key]


def check_device(device) -> torch.device:
    """``device`` (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"`` or a torch.device) as a device this build can use.

    Raises :class:`ModelSettingsError` for other types, unknown names and devices that are not
    available (e.g. ``"cuda"`` on a CPU-only build or a machine without a GPU).
    """
    if not isinstance(device, (str, torch.device)):
        raise ModelSettingsError(f"device must be a name such as 'cpu' or 'cuda:0' or a torch.device, got {device!r}")
    try:
        dev = torch.device(device)
    except RuntimeError:
        raise ModelSettingsError(f"device {device!r} is not a device name; use 'cpu', 'cuda', 'cuda:N' or 'mps'") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            why = "this PyTorch build has no CUDA support" if torch.version.cuda is None else "no CUDA GPU is visible"
            raise ModelSettingsError(f"device {device!r}: {why}; use device='cpu'")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ModelSettingsError(f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) are visible")
    elif dev.type == "mps":
        if not torch.backends.mps.is_available():
            raise ModelSettingsError(f"device {device!r}: MPS is not available here; use device='cpu'")
    elif dev.type != "cpu":
        raise ModelSettingsError(f"device {device!r}: predict runs on 'cpu', 'cuda' or 'mps', not {dev.type!r}")
    return dev


def _default_window(times):
    if times.size < 2:
        raise ShapeError("window_us: required with a single time in times_us (the bin length in µs)")
    return int(np.median(np.diff(np.sort(times))))


def _seeded_maps(net, lx, rx, hx, cx, device, runtime: str, precision: str):
    """The seeded network, one label at a time, each bin pair's features computed once (:mod:`._bin_cache`):
    labels one bin apart, in one call or one call each, compute the features of one new bin pair per label.

    ``runtime``: ``"torch"``, ``"onnxruntime"`` or ``"auto"`` (measured here, on the first label, if not
    recorded). Returns padded ``disparity``, ``confidence`` ``[N, H', W']`` and the rows of padding on top.
    """
    num_disp, num_bins = net.settings.num_disp, lx.shape[1]
    pad = lambda x: pad_for_network(x.to(device), num_disp)  # noqa: E731 — (padded, top)
    seeds = lambda i: (_pad_hints(hx[i:i + 1].to(device), num_disp),  # noqa: E731
                       None if cx is None else _pad_hints(cx[i:i + 1].to(device), num_disp))
    runner = net
    if runtime != "torch":
        left, right = pad(lx[:1, -1])[0], pad(rx[:1, -1])[0]  # the first label's newest bin pair [1, C, H', W']
        onnx_net = onnx_network(net, *left.shape[-2:])
        if runtime == "auto":  # timed on what a label costs once its older bins are held (a live run, many labels)
            def one_new_bin(runner):
                fl, fr = runner.encode_bin(left, right)
                held = lambda f: f[:, None].expand(-1, num_bins, -1, -1, -1)  # noqa: E731 — stand-ins of the held bins
                return runner.decode(held(fl), held(fr), left, *seeds(0))

            runtime = choose_runtime(net, lambda: one_new_bin(net), lambda: one_new_bin(onnx_net), *left.shape[-2:],
                                     timed="one new bin")
        runner = net if runtime == "torch" else onnx_net
    cache = bin_feature_cache(net, runtime, precision, device)
    disparities, confidences = [], []
    for i in range(lx.shape[0]):
        feats = [cache.get(lx[i, k], rx[i, k]) for k in range(num_bins)]
        missing = [k for k, f in enumerate(feats) if f is None]
        if missing:
            fl, fr = runner.encode_bin(pad(lx[i, missing])[0], pad(rx[i, missing])[0])
            for j, k in enumerate(missing):
                feats[k] = (fl[j:j + 1], fr[j:j + 1])
                cache.put(lx[i, k], rx[i, k], feats[k])
        reference, top = pad(lx[i:i + 1, -1])
        disp, conf = runner.decode(torch.stack([f for f, _ in feats], dim=1), torch.stack([f for _, f in feats], dim=1),
                                   reference, *seeds(i))
        disparities.append(disp)
        confidences.append(conf)
    return torch.cat(disparities), torch.cat(confidences), top


def _stream_inputs(left, right, net, times_us, window_us):
    from ..events import EventStream
    from ..representations import paper_image

    if not isinstance(right, EventStream):
        raise ShapeError(f"right: expected an EventStream like left, found {type(right).__name__}")
    if (right.width, right.height) != (left.width, left.height):
        raise ShapeError(f"right: sensor {right.width}x{right.height} differs from left's {left.width}x{left.height} "
                         "(width x height); rectify both onto one image size first")
    if times_us is None:
        raise ShapeError("times_us: required with event streams (the label times the bins end at, µs)")
    if net.settings.in_channels != 3:
        raise ShapeError(f"left: event streams are turned into the 3-channel paper image, but the network takes "
                         f"{net.settings.in_channels} channels; pass ready input tensors instead")
    times = np.atleast_1d(np.asarray(times_us, dtype=np.int64))
    if times.size == 0:
        raise ShapeError("times_us: empty; give at least one label time (µs) to predict at")
    window = _default_window(times) if window_us is None else int(window_us)
    if isinstance(net, ActiveEventNet):
        ends = times[:, None]
    else:
        s = net.settings
        causal = getattr(s, "window", "causal") == "causal"  # the seeded network is always causal
        offsets = np.arange(s.num_bins) - (s.num_bins - 1 if causal else s.reference_bin)
        ends = times[:, None] + offsets[None, :] * window
    with keep_torch_threads():
        images = [paper_image(stream, times_us=ends.ravel(), window_us=window) for stream in (left, right)]
    shape = (times.size, *ends.shape[1:], *images[0].shape[1:])
    batched = np.ndim(times_us) > 0
    return [torch.from_numpy(im.reshape(shape).squeeze(1) if isinstance(net, ActiveEventNet) else im.reshape(shape))
            for im in images], batched


def _torch_forward(net, pair, guide):
    """One batch through the torch network: ``(disparity, confidence or None)`` ``[B, H', W']``."""
    if isinstance(net, ActiveEventNet):
        return net.disparity_and_confidence(*pair, **guide)
    return net(*pair, **guide), None


def _tensor_inputs(left, right, net):
    rank = 4 if isinstance(net, ActiveEventNet) else 5
    layout = "[B, C, H, W] or [C, H, W]" if rank == 4 else "[B, T, C, H, W] or [T, C, H, W]"
    out = []
    for name, x in (("left", left), ("right", right)):
        t = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x)
        if t.ndim not in (rank - 1, rank) or not t.is_floating_point():
            raise ShapeError(f"{name}: expected a float array {layout}, found shape {tuple(t.shape)}, dtype {t.dtype}")
        if t.numel() == 0:
            raise ShapeError(f"{name}: empty input of shape {tuple(t.shape)}; every dimension must be at least 1")
        finite = torch.isfinite(t)
        if not finite.all():
            index = tuple(int(i) for i in torch.nonzero(~finite)[0])
            raise ShapeError(f"{name}: value {float(t[index])} at index {index}; network inputs must be finite")
        out.append(t.float())
    if out[0].shape != out[1].shape:
        raise ShapeError(f"left and right must have the same shape, found {tuple(out[0].shape)} and {tuple(out[1].shape)}")
    batched = out[0].ndim == rank
    return [t if batched else t.unsqueeze(0) for t in out], batched


def pad_for_network(x: torch.Tensor, num_disp: int, *, value: float = 0.0) -> tuple[torch.Tensor, int]:
    """Pad ``[..., H, W]`` with ``value`` (0; NaN for a seed map: no seed) on the top and the right to
    multiples of 16 (and W/4 ≥ num_disp).

    Returns the padded tensor and the number of rows added on top (crop with ``[..., top:, :W]``).
    """
    height, width = x.shape[-2:]
    new_h = 16 * math.ceil(height / 16)
    new_w = max(16 * math.ceil(width / 16), 16 * math.ceil(4 * num_disp / 16))
    top = new_h - height
    return F.pad(x, (0, new_w - width, top, 0), value=value), top


def _hint_inputs(hints, hint_confidence, n: int, shape, batched: bool):
    """Hints / confidence as float32 tensors ``[N, H, W]`` matching the inputs (None stays None)."""
    layout = "[N, H, W]" if batched else "[H, W]"
    expected = (n, *shape) if batched else tuple(shape)
    if hints is None and hint_confidence is not None:
        raise ShapeError("hint_confidence: given without hints")
    out = []
    for name, x in (("hints", hints), ("hint_confidence", hint_confidence)):
        if x is None:
            out.append(None)
            continue
        t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))
        if not t.is_floating_point():
            raise ShapeError(f"{name}: expected a float array {layout} (NaN = no hint), found dtype {t.dtype}")
        if tuple(t.shape) != expected:
            raise ShapeError(f"{name}: expected shape {expected} {layout} to match the inputs, found {tuple(t.shape)}")
        t = t.detach().float()
        out.append(t if batched else t.unsqueeze(0))
    return out


def _frame_inputs(net, frames_left, frames_right, frame_times_us, times_us, n: int, shape):
    """Frame pairs and ages for each of the ``n`` output maps: ``(left, right, age_us)`` or None.

    With label times, each map takes the newest frame at or before its time (age = label − frame
    time, µs); a map with no such frame gets age +inf (the events-only path). Without label times
    (ready input tensors) frames pair one-to-one with the samples, age 0.
    """
    if frames_left is None and frames_right is None:
        if frame_times_us is not None:
            raise ShapeError("frame_times_us: given without frames_left/frames_right")
        return None
    if not isinstance(net, ActiveEventNetPlusFusion):
        raise ModelSettingsError(f"frames_left/frames_right: {type(net).__name__} takes no frames; "
                                 "use model='activeeventnet_plus_fusion'")
    if frames_left is None or frames_right is None:
        raise ShapeError("frames_left and frames_right: give both or neither")
    channels = net.settings.frame_channels
    fl, fr = (frames_to_tensor(f, channels=channels) for f in (frames_left, frames_right))
    if fl.shape != fr.shape:
        raise ShapeError(f"frames_left and frames_right must have the same shape, found {tuple(fl.shape)} and "
                         f"{tuple(fr.shape)}")
    if tuple(fl.shape[-2:]) != tuple(shape):
        raise ShapeError(f"frames_left: frames of {tuple(fl.shape[-2:])} for events of {tuple(shape)} (H, W)")
    if times_us is None:
        if frame_times_us is not None:
            raise ShapeError("frame_times_us: only meaningful with event streams and times_us")
        if fl.shape[0] != n:
            raise ShapeError(f"frames_left: {fl.shape[0]} frames for {n} input samples (pair them one-to-one)")
        return fl, fr, torch.zeros(n)
    if frame_times_us is None:
        raise ShapeError("frame_times_us: required with event streams (the time of each frame, µs)")
    frame_times = np.atleast_1d(np.asarray(frame_times_us, dtype=np.int64))
    if frame_times.size != fl.shape[0]:
        raise ShapeError(f"frame_times_us: {frame_times.size} times for {fl.shape[0]} frames")
    if np.any(np.diff(frame_times) < 0):
        raise ShapeError("frame_times_us: must be sorted (oldest frame first)")
    labels = np.atleast_1d(np.asarray(times_us, dtype=np.int64))
    newest = np.searchsorted(frame_times, labels, side="right") - 1
    chosen = np.clip(newest, 0, None)
    age = np.where(newest >= 0, labels - frame_times[chosen], np.inf).astype(np.float32)
    return fl[chosen], fr[chosen], torch.from_numpy(age)


def _pad_hints(x, num_disp):
    """Pad hints like :func:`pad_for_network` pads the inputs, with NaN (no hint) instead of zeros."""
    return None if x is None else pad_for_network(x, num_disp, value=float("nan"))[0]


def predict(left, right, *, model="activeeventnet", weights=None, precision: str = "auto", device=None,
            times_us=None, window_us: int | None = None, max_disp: int | None = None,
            return_confidence: bool = False, batch_size: int = 4, hints=None, hint_confidence=None,
            guidance=None, frames_left=None, frames_right=None, frame_times_us=None, f_mod=None,
            runtime: str | None = None):
    """Disparity of the left view with ActiveEventNet, ActiveEventNet+ or its events + frames fusion.

    Parameters
    ----------
    left, right : EventStream, or array/Tensor
        Event streams (with ``times_us``), or the network input exactly as the network takes it:
        ActiveEventNet ``[B, C, H, W]`` / ``[C, H, W]`` (e.g. the ImageNet-normalised 3-channel
        event image of :func:`hybridstereo.representations.paper_image`); ActiveEventNet+
        ``[B, T, C, H, W]`` / ``[T, C, H, W]``, bins oldest first. Any H, W: padding to multiples of
        16 (zeros on the top and right, as the public code) and cropping back happen inside.
    model : {"activeeventnet", "activeeventnet_plus", "activeeventnet_plus_fusion", "activeeventnet_plus_seeded"} or a network instance
        ``"activeeventnet_plus_seeded"`` refines a classical seed: ``hints`` / ``hint_confidence`` are
        its seed; with event streams and no hints it computes census_pattern itself
        (:func:`classical_hints`, at the projector frequency ``f_mod``). A named model is loaded and
        prepared once per state of its weights file (the 4 most recent are kept), so calls in a loop reuse it.
    weights : str or Path, optional
        A safetensors file; None means the shipped weights of ``model`` (a network instance is then
        used as it is).
    precision : {"auto", "fp32", "bf16"}
        ``"bf16"``: autocast to bfloat16 with channels-last memory (raises
        :class:`~hybridstereo.UnsupportedPrecisionError` on a CPU without bf16 convolutions);
        ``"auto"``: bf16 where the CPU has AMX-BF16 (or the CUDA device supports bf16), else fp32
        (:func:`hybridstereo.resolve_precision`).
    device : str or torch.device, optional
        Where the network runs; default the device of a ``left`` tensor, else ``"cpu"``.
    times_us : int or array of int, optional
        Label times (µs) the bins end at (DESIGN §2); one map per entry. ActiveEventNet+ uses the
        T bins ending at ``t, t − window_us, …`` (causal) or centred on ``t`` (``window="centred"``).
    window_us : int, optional
        Bin length in µs; default the median spacing of ``times_us``.
    max_disp : int, optional
        Checked against the network's setting (a mismatch raises :class:`WeightsError`).
    return_confidence : bool
        Also return the confidence: the peak softmax probability of the last stage (ActiveEventNet) or
        the seeded network's confidence head.
    batch_size : int
        Samples per forward pass (the seeded network runs one label per pass and computes each bin pair's
        features once: windows that share bins, in one call or in consecutive calls, reuse them).
    hints : array or Tensor, shape (H, W) or (N, H, W), float, optional
        Disparity hints in full-resolution pixels (NaN = no hint), one map per output map (e.g. the
        classical answers of :func:`classical_hints`); a Gaussian factor around each hint weighs the
        output probabilities and/or the cost volume (``guidance.where``; guided stereo, Poggi et al.
        2019; no retraining needed). None: the unguided prediction, unchanged.
    hint_confidence : array or Tensor, same shape as ``hints``, optional
        Confidence of each hint in [0, 1]; None: 1 for every hint.
    guidance : GuidanceSettings, optional
        Gain ``k``, width ``c``, pooling rule, place (None: k = 10, c = 1, confident majority, at the output).
    frames_left, frames_right : uint8 array, shape (H, W), (F, H, W) or (F, H, W, 3), optional
        APS frames for ``activeeventnet_plus_fusion``. With event streams, each output map takes the
        newest frame at or before its label time (``frame_times_us``), whatever its age; a map with
        none, or a frame older than the network's ``max_frame_age_us``, is computed from events
        alone (exactly the events-only output). With ready input tensors, one frame per sample.
        None: events only.
    frame_times_us : int or array of int, shape (F,), optional
        Time of each frame (µs, the event time base), oldest first; required with event streams.
    f_mod : float, optional
        Projector frequency (Hz) for the seeded network's own census_pattern seed; None estimates it
        from the events of each call (about +43 ms per one-label call at 346×260, ``benchmarks/seeded.py`` on a
        2-core AMD EPYC Zen 3, so a live caller should pass it).
    runtime : {"auto", "torch", "onnxruntime"}, optional
        What runs the network. ``"auto"``: the faster of torch and ONNX Runtime for this network, input
        size, thread count and CPU, measured on the first such call and recorded in the cache folder
        (the first call also exports the graph: seconds; :mod:`hybridstereo.learned._runtime`); torch
        where ONNX Runtime cannot run the call (hints, guidance, frames, bf16, a GPU). ``"onnxruntime"`` raises
        :class:`ModelSettingsError` where it cannot run. None: ``$HYBRIDSTEREO_RUNTIME``, else ``"auto"``.

    Returns
    -------
    disparity : ndarray or Tensor, shape (B, H, W) or (H, W), float32
        ``(H, W)`` for an unbatched input or a scalar ``times_us``. The type follows the input
        (kornia's habit): a ``left`` tensor gives a tensor on ``left``'s device, NumPy arrays and
        event streams give NumPy.
    confidence : ndarray or Tensor, same shape and type, float32
        Only with ``return_confidence=True``.
    """
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ModelSettingsError(f"batch_size must be a positive integer, got {batch_size!r}")
    tensor_in = isinstance(left, torch.Tensor)
    if device is None:
        device = left.device if tensor_in else "cpu"
    check_device(device)
    if precision not in PRECISIONS:
        raise ModelSettingsError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    from ..events import EventStream

    precision = resolve_precision(precision, device)

    net = _network_for(model, weights, max_disp, precision)
    seeded = isinstance(net, ActiveEventNetPlusSeeded)
    if return_confidence and not isinstance(net, (ActiveEventNet, ActiveEventNetPlusSeeded)):
        raise ModelSettingsError("return_confidence is offered for ActiveEventNet and the seeded network only")
    if f_mod is not None and not seeded:
        raise ModelSettingsError("f_mod: only the seeded network computes a census_pattern seed (pass hints otherwise)")
    if seeded and guidance is not None:
        raise ModelSettingsError("guidance: the seeded network takes its hints as a seed, not as guidance")
    runtime = default_runtime() if runtime is None else runtime
    if runtime not in RUNTIMES:
        raise ModelSettingsError(f"runtime must be one of {RUNTIMES}, got {runtime!r}")
    if isinstance(left, EventStream):
        (lx, rx), batched = _stream_inputs(left, right, net, times_us, window_us)
    else:
        if times_us is not None or window_us is not None:
            raise ShapeError("times_us/window_us: only meaningful with event streams, not ready input tensors")
        (lx, rx), batched = _tensor_inputs(left, right, net)
    check_guidance(guidance)
    if seeded and hints is None:
        if not isinstance(left, EventStream):
            raise ShapeError("hints: the seeded network needs its seed (hints, e.g. from classical_hints) with "
                             "ready input tensors; with event streams it computes census_pattern itself")
        from ._guidance import classical_hints

        times = np.atleast_1d(np.asarray(times_us, dtype=np.int64))
        window = _default_window(times) if window_us is None else int(window_us)
        hints, hint_confidence = classical_hints(left, right, times_us, window, method="census_pattern",
                                                 max_disp=net.settings.max_disp, f_mod=f_mod)
    hx, cx = _hint_inputs(hints, hint_confidence, lx.shape[0], lx.shape[-2:], batched)
    fx = _frame_inputs(net, frames_left, frames_right, frame_times_us,
                       times_us if isinstance(left, EventStream) else None, lx.shape[0], lx.shape[-2:])
    device = torch.device(device)
    height, width = lx.shape[-2:]
    if runtime != "torch":
        why = ineligible(net, device=device, precision=precision,
                         extras=fx is not None or (not seeded and (hx is not None or guidance is not None)))
        if why is not None and runtime == "onnxruntime":
            raise ModelSettingsError(f"runtime='onnxruntime': {why}")
        runtime = "torch" if why is not None or (runtime == "auto" and spinning_openmp()) else runtime
    was_training = net.training
    net.eval().to(device)
    autocast = (torch.autocast(device.type, dtype=torch.bfloat16) if precision == "bf16"
                else contextlib.nullcontext())
    disparities, confidences = [], []
    try:
        with torch.inference_mode(), autocast:
            if seeded:
                disp, conf, top = _seeded_maps(net, lx, rx, hx, cx, device, runtime, precision)
                disparities.append(disp[:, top:, :width].float().cpu())
                confidences.append(conf[:, top:, :width].float().cpu())
            for i in ([] if seeded else range(0, lx.shape[0], batch_size)):
                pair = []
                for x in (lx[i:i + batch_size], rx[i:i + batch_size]):
                    padded, top = pad_for_network(x.to(device), net.settings.num_disp)
                    pair.append(padded)  # the prepared feature extractors take it channels-last themselves
                guide = {}
                if hx is not None:
                    guide = {"hints": _pad_hints(hx[i:i + batch_size].to(device), net.settings.num_disp),
                             "hint_confidence": None if cx is None else
                             _pad_hints(cx[i:i + batch_size].to(device), net.settings.num_disp),
                             "guidance": guidance}
                if fx is not None:
                    frames = []
                    for f in fx[:2]:
                        padded, _ = pad_for_network(f[i:i + batch_size].to(device), net.settings.num_disp)
                        frames.append(padded.contiguous(memory_format=torch.channels_last)
                                      if precision == "bf16" else padded)
                    guide.update(frames_left=frames[0], frames_right=frames[1],
                                 frame_age_us=fx[2][i:i + batch_size].to(device))
                if runtime != "torch":
                    onnx_net = onnx_network(net, *pair[0].shape[-2:])
                    if runtime == "auto":
                        one_pair = [x[:1] for x in pair]  # the choice is timed on one map
                        one_guide = {k: None if v is None else v[:1] for k, v in guide.items()}
                        runtime = choose_runtime(net, lambda: _torch_forward(net, one_pair, one_guide),
                                                 lambda: onnx_net(*one_pair, **one_guide), *pair[0].shape[-2:])
                disp, conf = (_torch_forward(net, pair, guide) if runtime == "torch" else onnx_net(*pair, **guide))
                if conf is not None:
                    confidences.append(conf[:, top:, :width].float().cpu())
                disparities.append(disp[:, top:, :width].float().cpu())
    finally:
        net.train(was_training)
    outputs = [torch.cat(disparities)] + ([torch.cat(confidences)] if return_confidence else [])
    if tensor_in:  # tensor in, tensor out, on the input's device
        outputs = [o.to(left.device) for o in outputs]
    else:
        outputs = [o.numpy().astype(np.float32, copy=False) for o in outputs]
    disparity = outputs[0]
    confidence = outputs[1] if return_confidence else None
    if not batched:
        disparity = disparity[0]
        confidence = confidence[0] if return_confidence else None
    return (disparity, confidence) if return_confidence else disparity
