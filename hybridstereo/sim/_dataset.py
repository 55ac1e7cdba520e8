"""Writing simulated sequences to the DSEC-like layout (DESIGN §3), one at a time or as a split dataset."""

from __future__ import annotations

import dataclasses
import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from .._atomic import atomic_output
from ._errors import SimulationError
from ._settings import APSSettings, RigSettings, SamplingSettings, SimulationSettings
from ._simulate import Simulator, ideal_calibration, simulation_meta

#: Default chunk written per call of the simulator (a multiple of the 5 ms block).
DEFAULT_CHUNK_US = 250_000


def sequence_name(settings: SimulationSettings) -> str:
    """Folder name of a sequence: ``<preset>_<motion>_<light>_proj-<on|off>_s<seed>``."""
    proj = "on" if settings.projector.enabled else "off"
    return f"{settings.preset}_{settings.motion}_{settings.light}_proj-{proj}_s{settings.seed}"


def write_sequence(settings: SimulationSettings, seq_dir, *, chunk_us: int = DEFAULT_CHUNK_US, source=None,
                   overwrite: bool = False, extra_meta: dict | None = None, progress=None) -> dict:
    """Simulate one sequence and write it atomically to ``seq_dir`` (DESIGN §3 layout).

    The events are streamed chunk by chunk; nothing appears at ``seq_dir`` until the whole
    sequence is written (an interrupted run leaves no partial folder).

    Parameters
    ----------
    settings : SimulationSettings
    seq_dir : path-like
    chunk_us : int
        Simulation chunk (multiple of ``settings.sampling.block_us``).
    source : optional
        View source (e.g. :func:`~hybridstereo.sim.stereo_pair_source`).
    extra_meta : dict, optional
        Added to ``meta.json`` (e.g. the split).
    progress : callable, optional
        Called with the simulated time (s) after each chunk.

    Returns
    -------
    stats : dict
        :meth:`Simulator.summary` of the run.
    """
    from ..io.dataset import SequenceWriter

    block = settings.sampling.block_us
    chunk_us = int(chunk_us) - int(chunk_us) % block or block
    sim = Simulator(settings, source=source)
    with SequenceWriter(seq_dir, width=settings.rig.width, height=settings.rig.height, t_offset_us=0,
                        overwrite=overwrite) as writer:
        for chunk in sim.chunks(chunk_us):
            writer.append_events("left", chunk.left)
            writer.append_events("right", chunk.right)
            for t, d in zip(chunk.label_times_us, chunk.disparity):
                writer.add_disparity(int(t), d)
            for t, fl, fr in zip(chunk.frame_times_us, chunk.frames_left, chunk.frames_right):
                writer.add_frame("left", int(t), fl)
                writer.add_frame("right", int(t), fr)
            if progress is not None:
                progress(sim.t_us * 1e-6)
        stats = sim.summary()
        meta = simulation_meta(settings, source_name=getattr(source, "name", None),
                               scene=getattr(sim.source, "scene", None))
        meta["stats"] = {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in stats.items()}
        meta.update(extra_meta or {})
        writer.set_calibration(ideal_calibration(settings))
        writer.set_meta(meta)
    return stats


@dataclasses.dataclass(frozen=True)
class DatasetPlan:
    """Sequences of the default simulated training set, fixed by a seed.

    Every training / validation sequence is a random preset, motion, light and projector
    condition (projector on 3 times out of 4); the test split also holds the real
    Middlebury motorcycle pair rendered as an active recording (never used for training).
    ``max_depth`` caps the adaptive scene sampling at ``200 · 2^max_depth`` Hz (default 1.6 kHz)
    so fast scenes stay affordable; ``meta.json`` records how often the cap was reached.
    ``aps_rate_hz`` > 0 also renders grey APS frames at that rate in every sequence (the real pair
    included; ``images/<camera>/``, frame k at ``(k + 1) / aps_rate_hz``) for events + frames
    training; record the highest rate needed (lower rates are subsampled from it at training time,
    exactly when they divide it: 30 Hz serves 5, 10 and 15 Hz). The frames use their own noise
    stream, so the events, labels and sequence names are those of the same plan without frames;
    0 (the default) writes no frames.
    """

    n_train: int = 6
    n_val: int = 1
    n_test: int = 1
    duration_s: float = 2.0
    seed: int = 0
    real_pair_in_test: bool = True
    rig: RigSettings = dataclasses.field(default_factory=RigSettings)
    max_depth: int = 3
    aps_rate_hz: float = 0.0

    def __post_init__(self):
        for name in ("n_train", "n_val", "n_test"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise SimulationError(f"DatasetPlan.{name} must be a non-negative integer, got {v!r}")
        if not self.duration_s > 0:
            raise SimulationError(f"DatasetPlan.duration_s must be positive, got {self.duration_s!r}")
        self.aps  # validates aps_rate_hz

    @property
    def aps(self) -> APSSettings:
        """APS settings of every sequence (default exposure; no frames when ``aps_rate_hz`` is 0)."""
        try:
            rate = float(self.aps_rate_hz)
        except (TypeError, ValueError):
            raise SimulationError(f"DatasetPlan.aps_rate_hz must be a number ≥ 0, got {self.aps_rate_hz!r}") from None
        if not rate >= 0:
            raise SimulationError(f"DatasetPlan.aps_rate_hz must be ≥ 0 (0 = no frames), got {self.aps_rate_hz!r}")
        if rate == 0:
            return APSSettings()
        return APSSettings(rate_hz=rate, exposure_us=min(APSSettings.exposure_us, 0.5e6 / rate))

    def jobs(self) -> list[tuple[str, str, dict]]:
        """(split, sequence name, job description) for every sequence, in a fixed order."""
        from ._scene import PRESETS

        rng = np.random.default_rng([self.seed, 0xDA7A])
        jobs = []
        n = 0
        for split, count in (("train", self.n_train), ("val", self.n_val), ("test", self.n_test)):
            for _ in range(count):
                preset = PRESETS[n % len(PRESETS)] if n < len(PRESETS) else str(rng.choice(PRESETS))
                motion = str(rng.choice(["static", "slow", "slow", "fast", "vibration"]))
                if preset == "static":
                    motion = "static"
                light = str(rng.choice(["normal", "normal", "low"]))
                proj = bool(rng.random() < 0.75)
                seq_seed = int(rng.integers(0, 2**31))
                settings = SimulationSettings.from_preset(preset, duration_s=self.duration_s, projector=proj,
                                                          light=light, motion=motion, seed=seq_seed, rig=self.rig)
                settings = settings.replace(sampling=SamplingSettings(max_depth=self.max_depth), aps=self.aps)
                jobs.append((split, sequence_name(settings), {"settings": settings}))
                n += 1
        if self.real_pair_in_test:
            jobs.append(("test", "middlebury_motorcycle_active", {"real_pair": True,
                                                                  "duration_s": min(self.duration_s, 1.0),
                                                                  "seed": self.seed, "width": self.rig.width,
                                                                  "distortion": (self.rig.distortion_left,
                                                                                 self.rig.distortion_right),
                                                                  "aps": self.aps}))
        return jobs


def _run_job(seq_dir: str, job: dict, split: str, threads: int) -> dict:
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    source = None
    if job.get("real_pair"):
        from ._stereo_pair import motorcycle_settings, stereo_pair_source

        settings = motorcycle_settings(duration_s=job["duration_s"], seed=job["seed"], width=job["width"])
        dl, dr = job.get("distortion", (None, None))
        if dl is not None or dr is not None:  # the plan's lenses on the pair's rig
            settings = settings.replace(rig=dataclasses.replace(settings.rig, distortion_left=dl, distortion_right=dr))
        if job.get("aps") is not None:
            settings = settings.replace(aps=job["aps"])
        source = stereo_pair_source(settings)
    else:
        settings = job["settings"]
    stats = write_sequence(settings, seq_dir, source=source, extra_meta={"split": split,
                                                                         "use": "test only" if source else "any"})
    return {"sequence": seq_dir, "events_per_s": stats["left_events_per_s"]}


def simulate_dataset(out_dir, plan: DatasetPlan | None = None, *, workers: int | None = None,
                     progress: bool = True, splits=("train", "val", "test")) -> list[str]:
    """Write the default simulated dataset as ``out_dir/{train,val,test}/<sequence>/``.

    Resumable: sequences whose folder exists (written atomically, so complete) are skipped.
    A folder whose ``dataset.json`` records another plan (e.g. another duration) is refused
    with :class:`SimulationError`, so one dataset never mixes two plans. Sequences run in
    parallel processes.

    Parameters
    ----------
    out_dir : path-like
    plan : DatasetPlan, optional
    workers : int, optional
        Processes (default: CPU count, at most the number of sequences).
    progress : bool
        Show a tqdm bar.
    splits : sequence of {"train", "val", "test"}
        Splits to write now (e.g. only ``("test",)`` to evaluate): the plan, its index and every
        sequence are the same as in a full write, which a later call with the other splits completes.

    Returns
    -------
    written : list of str
        Sequence folders written by this call (the skipped ones excluded).
    """
    from tqdm import tqdm

    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SimulationError(f"workers must be a positive integer (processes) or None, got {workers!r}")
    plan = plan or DatasetPlan()
    unknown = sorted(set(splits) - {"train", "val", "test"})
    if unknown or not splits:
        raise SimulationError(f"splits must be a non-empty subset of train, val, test; got {list(splits)!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    planned = json.loads(json.dumps(dataclasses.asdict(plan), default=str))
    index = out / "dataset.json"
    if index.is_file():
        try:
            stored = json.loads(index.read_text()).get("plan")
        except (ValueError, AttributeError) as exc:
            raise SimulationError(f"{index}: not a readable dataset index ({exc}); remove it or use another "
                                  "folder") from None
        if stored != planned:
            changed = sorted(k for k in set(stored or {}) | set(planned) if (stored or {}).get(k) != planned.get(k))
            details = ", ".join(f"{k}: {(stored or {}).get(k)!r} there, {planned.get(k)!r} now" for k in changed)
            raise SimulationError(f"{out}: holds a dataset of another plan ({details}); write it to another "
                                  "folder, or delete this one to start again")
    todo = []
    for split, name, job in plan.jobs():
        seq_dir = out / split / name
        if split not in splits or (seq_dir / "meta.json").is_file():
            continue
        todo.append((str(seq_dir), job, split))
    with atomic_output(index, overwrite=True) as tmp:
        tmp.write_text(json.dumps({
            "generator": "hybridstereo.sim", "plan": planned,
            "splits": {s: sorted(n for sp, n, _ in plan.jobs() if sp == s) for s in ("train", "val", "test")},
            "note": "test/middlebury_motorcycle_active comes from a real stereo pair: evaluation only, never training",
        }, indent=2))
    if not todo:
        return []
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    threads = max(1, (os.cpu_count() or 1) // workers)
    written = []
    bar = tqdm(total=len(todo), desc="simulate-dataset", unit="seq", disable=not progress)
    if workers == 1:
        for seq_dir, job, split in todo:
            written.append(_run_job(seq_dir, job, split, threads)["sequence"])
            bar.update(1)
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(_run_job, seq_dir, job, split, threads) for seq_dir, job, split in todo]
            for fut in as_completed(futures):
                written.append(fut.result()["sequence"])
                bar.update(1)
    bar.close()
    return sorted(written)
