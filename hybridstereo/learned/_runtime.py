"""Which runtime runs a network's forward pass in :func:`predict`: PyTorch or ONNX Runtime, the faster one.

``runtime="auto"`` (the default) measures both once per machine and network and keeps the faster:
the first eligible call exports the network to ONNX for its padded input size (:func:`export_onnx`,
seconds), times one map through each runtime (the seeded network: a map whose older bins' features are
held, as in a live run; one warm-up, then three interleaved passes, medians) and
records the choice. Exported graphs and choices live in the cache folder (``$HYBRIDSTEREO_CACHE_DIR``,
else ``$XDG_CACHE_HOME/hybridstereo``, else ``~/.cache/hybridstereo``), keyed by the weights' SHA-256,
the input size, the thread count, the CPU (:func:`hybridstereo.cpu_info`) and both libraries' versions,
so later processes reuse them. ``$HYBRIDSTEREO_RUNTIME`` sets the default of ``predict(runtime=)``.

ONNX Runtime runs fp32 on the CPU, one map per pass, with as many threads as torch, which do not spin
between runs; it is eligible for
ActiveEventNet, ActiveEventNet+ and the seeded network without hints (the seeded network's seed is its
input), frames or guidance. The seeded network runs as two graphs, its features of one bin pair and the
rest, so that, as in torch, each bin pair's features are computed once (:mod:`._bin_cache`). ``auto`` uses
torch elsewhere, and where ``OMP_WAIT_POLICY=ACTIVE`` makes torch's idle threads spin beside ONNX Runtime's
(:func:`spinning_openmp`). An explicit ``runtime="onnxruntime"`` that cannot be
honoured raises :class:`ModelSettingsError` naming why.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import statistics
import tempfile
import time
import weakref
from collections import OrderedDict
from pathlib import Path

import torch

from .._atomic import atomic_output
from .._cpu import cpu_info
from ._errors import ModelSettingsError
from ._export import GRAPH_INPUTS, export_onnx
from ._seeded import ActiveEventNetPlusSeeded, fill_seed
from ._snapshot import weights_version

RUNTIMES = ("auto", "torch", "onnxruntime")
_CHOICES = "runtime_choices.json"
_log = logging.getLogger("hybridstereo.runtime")
_digests: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # network → (weights_version, SHA-256)
_sessions: OrderedDict = OrderedDict()  # (graph key, threads) → OnnxNetwork, this process, the 8 most recent


def default_runtime() -> str:
    """``$HYBRIDSTEREO_RUNTIME`` if set (checked), else ``"auto"``."""
    value = os.environ.get("HYBRIDSTEREO_RUNTIME", "auto")
    if value not in RUNTIMES:
        raise ModelSettingsError(f"$HYBRIDSTEREO_RUNTIME must be one of {RUNTIMES}, got {value!r}")
    return value


def cache_dir() -> Path:
    """The folder of exported graphs and runtime choices (see the module docstring)."""
    if os.environ.get("HYBRIDSTEREO_CACHE_DIR"):
        return Path(os.environ["HYBRIDSTEREO_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "hybridstereo"


def onnxruntime_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def ineligible(net, *, device, precision: str, extras: bool) -> str | None:
    """Why ONNX Runtime cannot run this call (None: it can). ``extras``: hints, guidance or frames given."""
    if type(net) not in GRAPH_INPUTS:
        return f"{type(net).__name__} has no ONNX graph (ActiveEventNet, ActiveEventNet+ and the seeded network do)"
    if torch.device(device).type != "cpu":
        return f"ONNX Runtime runs on the CPU here, not on {device!r}"
    if precision != "fp32":
        return f"ONNX Runtime runs fp32, precision {precision!r} was asked for"
    if extras:
        return "hints, guidance and frames run in torch only (the seeded network's seed is its own input)"
    if not onnxruntime_available():
        return "onnxruntime is not installed (pip install 'hybridstereo[export]')"
    return None


def spinning_openmp() -> str | None:
    """Why ``auto`` keeps torch in this process (None: no reason).

    With ``OMP_WAIT_POLICY=ACTIVE`` and more than one torch thread, torch's idle OpenMP workers spin for
    good once torch has run, and ONNX Runtime's own thread pool shares the cores with them (``benchmarks/seeded.py``,
    AMD EPYC, AVX2, 2 threads: the seeded network in ONNX Runtime 489 ms, against 313 ms with ``PASSIVE``).
    """
    if os.environ.get("OMP_WAIT_POLICY", "").strip().upper() == "ACTIVE" and torch.get_num_threads() > 1:
        return "OMP_WAIT_POLICY=ACTIVE: torch's idle OpenMP threads spin and slow ONNX Runtime's thread pool"
    return None


def _weights_digest(net) -> str:
    """SHA-256 (20 hex digits) of ``net``'s class, settings and weights; recomputed when the weights changed."""
    version = weights_version(net)
    known = _digests.get(net)
    if known is None or known[0] != version:
        h = hashlib.sha256(f"{type(net).__name__} {net.settings!r}".encode())
        for name, tensor in sorted(net.state_dict().items()):
            h.update(name.encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
        _digests[net] = known = (version, h.hexdigest()[:20])
    return known[1]


def graph_key(net, height: int, width: int) -> str:
    """Names one exported graph: the network's weights and settings, the padded input size, torch's version."""
    return f"{type(net).__name__}-{_weights_digest(net)}-{height}x{width}-torch{torch.__version__}"


class OnnxNetwork:
    """One network exported for one padded input size, run by ONNX Runtime (fp32, one map per pass).

    ``__call__(left, right, seed=None, seed_confidence=None)`` takes the tensors the torch network takes
    (``[B, C, H, W]`` or ``[B, T, C, H, W]``; the seeded network's ``seed`` / ``seed_confidence`` ``[B, H, W]``)
    and returns ``(disparity, confidence)`` ``[B, H, W]`` float32 tensors (confidence None for ActiveEventNet+).
    The seeded network runs as its two exported parts (``export_onnx(part=...)``), which are also offered
    one by one as the torch network's :meth:`encode_bin` and :meth:`decode`.
    """

    def __init__(self, net, height: int, width: int, threads: int):
        self.kind = type(net)
        parts = ("features", "decode") if self.kind is ActiveEventNetPlusSeeded else ("all",)
        self.sessions = {part: self._session(net, part, height, width, threads) for part in parts}

    def _session(self, net, part: str, height: int, width: int, threads: int):
        import onnxruntime as ort

        folder = cache_dir() / "onnx"
        name = graph_key(net, height, width) + ("" if part == "all" else f"-{part}")
        path = folder / f"{name}.onnx"
        if not path.is_file():
            try:
                folder.mkdir(parents=True, exist_ok=True)
                with atomic_output(path, overwrite=True, suffix=".onnx") as tmp:
                    export_onnx(net, tmp, height=height, width=width, part=part)
            except OSError:  # a read-only cache: export for this process only
                self._tmp = getattr(self, "_tmp", None) or tempfile.TemporaryDirectory()
                path = export_onnx(net, Path(self._tmp.name) / path.name, height=height, width=width, part=part)
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        # no spinning after each run: predict alternates ONNX Runtime with Numba (the seed), SciPy and NumPy
        # work, whose threads the spinning ones slowed (benchmarks/seeded.py, 2 AVX2 cores: the seeded network
        # live with its seed 283 → 219–236 ms, the seed 50 → 34–39 ms; the peer ActiveEventNet unchanged)
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def _run(self, part: str, *inputs):
        session = self.sessions[part]
        feed = {arg.name: x.detach().cpu().float().contiguous().numpy() for arg, x in zip(session.get_inputs(), inputs)}
        return [torch.from_numpy(y) for y in session.run(None, feed)]

    def encode_bin(self, left, right):
        """The seeded network's features ``[B, 32, H/4, W/4]`` of one bin pair ``[B, C, H, W]`` each."""
        parts = [self._run("features", left[i:i + 1], right[i:i + 1]) for i in range(left.shape[0])]
        return torch.cat([fl for fl, _ in parts]), torch.cat([fr for _, fr in parts])

    def decode(self, fl, fr, reference, seed, seed_confidence=None):
        """The seeded network after its features (as :meth:`ActiveEventNetPlusSeeded.decode`): ``(disparity,
        confidence)`` ``[B, H, W]`` from features ``[B, T, 32, h, w]``, the newest left bin and the seed."""
        disparities, confidences = [], []
        for i in range(fl.shape[0]):
            s = seed[i:i + 1].float()
            c = torch.isfinite(s).float() if seed_confidence is None else seed_confidence[i:i + 1].float()
            disparity, confidence = self._run("decode", fl[i:i + 1], fr[i:i + 1], reference[i:i + 1], s, c,
                                              *fill_seed(s))
            disparities.append(disparity)
            confidences.append(confidence)
        return torch.cat(disparities), torch.cat(confidences)

    def __call__(self, left, right, seed=None, seed_confidence=None):
        if self.kind is ActiveEventNetPlusSeeded:
            feats = [self.encode_bin(left[:, k], right[:, k]) for k in range(left.shape[1])]
            fl = torch.stack([f for f, _ in feats], dim=1)
            fr = torch.stack([f for _, f in feats], dim=1)
            return self.decode(fl, fr, left[:, -1], seed, seed_confidence)
        outputs = [self._run("all", left[i:i + 1], right[i:i + 1]) for i in range(left.shape[0])]
        disparity = torch.cat([o[0] for o in outputs])
        return disparity, (torch.cat([o[1] for o in outputs]) if len(outputs[0]) > 1 else None)


def onnx_network(net, height: int, width: int) -> OnnxNetwork:
    """The ONNX Runtime form of ``net`` for padded inputs of ``height × width`` (exported once, cached)."""
    threads = torch.get_num_threads()
    key = (graph_key(net, height, width), threads)
    if key not in _sessions:
        _sessions[key] = OnnxNetwork(net, height, width, threads)
        while len(_sessions) > 8:  # e.g. a network evaluated between training steps: one graph per state
            _sessions.popitem(last=False)
    _sessions.move_to_end(key)
    return _sessions[key]


#: glibc's malloc thresholds (environment, read at process start): they change torch's speed here, since
#: with the defaults every tensor above 32 MiB is a fresh mmap and each of its pages faults on first touch
MALLOC_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")


def _choice_key(net, height: int, width: int, timed: str) -> str:
    import onnxruntime as ort

    malloc = ",".join(f"{name}={os.environ.get(name, 'default')}" for name in MALLOC_SETTINGS)
    what = "" if timed == "map" else f" | {timed}"
    return (f"{graph_key(net, height, width)} | {torch.get_num_threads()} threads | onnxruntime {ort.__version__} | "
            f"{cpu_info().describe()} | {malloc}{what}")


def _read_choices(path: Path) -> dict:
    try:
        choices = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return choices if isinstance(choices, dict) else {}


def choose_runtime(net, torch_pass, onnx_pass, height: int, width: int, *, timed: str = "map") -> str:
    """``"torch"`` or ``"onnxruntime"``, whichever ran one pass faster here (measured once, then recorded).

    ``torch_pass`` / ``onnx_pass``: callables running the same work through each runtime; ``timed`` names that
    work in the record's key (``"map"``: one whole map; the seeded network times ``"one new bin"``, a map whose
    older bins' features are held, as in a live run).
    """
    path = cache_dir() / _CHOICES
    key = _choice_key(net, height, width, timed)
    known = _read_choices(path).get(key)
    if isinstance(known, dict) and known.get("runtime") in ("torch", "onnxruntime"):
        return known["runtime"]
    passes = {"torch": torch_pass, "onnxruntime": onnx_pass}
    times = {name: [] for name in passes}
    for fn in passes.values():  # warm-up: oneDNN primitives, ORT's first-run allocations
        fn()
    for _ in range(3):
        for name, fn in passes.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    ms = {name: 1e3 * statistics.median(t) for name, t in times.items()}
    runtime = min(ms, key=ms.get)
    _log.info("runtime auto: %s %dx%d: torch %.0f ms, onnxruntime %.0f ms per %s -> %s (recorded in %s)",
              type(net).__name__, width, height, ms["torch"], ms["onnxruntime"], timed, runtime, path)
    choices = _read_choices(path)
    choices[key] = {"runtime": runtime, "torch_ms": round(ms["torch"], 1),
                    "onnxruntime_ms": round(ms["onnxruntime"], 1), "measured": time.strftime("%Y-%m-%d")}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path, overwrite=True) as tmp:
            Path(tmp).write_text(json.dumps(choices, indent=1, sort_keys=True))
    except OSError:  # a read-only cache: the choice holds for this process only
        _log.warning("runtime auto: cannot record the choice in %s", path)
    return runtime


__all__ = ["RUNTIMES", "OnnxNetwork", "cache_dir", "choose_runtime", "default_runtime", "ineligible",
           "onnx_network", "onnxruntime_available", "spinning_openmp"]
