"""Where the projector cannot help: dense EPE per simulated surface, beside how brightly the projector lights it.

Run (a simulated test split, e.g. ``simulate-dataset --out data/sim_v2 --train 24 --val 2 --test 3
--duration 1.5 --splits test``):

    .venv/bin/python benchmarks/seeded_by_surface.py data/sim_v2/test/indoor_slow_* \\
        data/sim_v2/test/indoor_static_* [--weights FILE] [--labels 8] [--peers activeeventnet activeeventnet_plus]

The sequence's ``meta.json`` settings rebuild its scene (``SimulationSettings.from_dict``; an unseen scene of
``write_unseen_dataset`` from its name and seed), and the renderer
gives, at each of the last ``--labels`` label times, which surface every left pixel sees and its irradiance from
ambient light (A) and from the projector at full power (P). A dot's modulation changes the log intensity by
``ln(1 + P / A)``; the event camera fires only where that exceeds its contrast threshold (0.25 by default).
Per surface (its kind, object id and median depth): its share of the valid ground-truth pixels, the 99th percentile of ``ln(1 + P / A)`` (the dot
centres), the share of its pixels where that is at least twice the threshold (a dot centre firing on every
edge), the share marked in the label's bin of the event image the plain networks read (``paper_image``:
one colour per pixel with any event, so where nearly every pixel is marked it has no texture left),
census_pattern's density there, and the dense EPE of the seeded network (and of ``--peers``) with the
surface's share of the summed error. Then the dense EPE over the "lit" surfaces (at least
:data:`LIT_SHARE` of their pixels at twice the threshold) and over the rest. The rendered ground truth is
checked against the recorded one first.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from seeded_by_seed_distance import answers_at, label_window_us, networks, parse_network_arguments

from hybridstereo.io.dataset import open_sequence
from hybridstereo.representations import paper_image
from hybridstereo.sim import UNSEEN_SCENES, SimulationSettings, Simulator, unseen_scene, unseen_settings

#: A surface is "lit" when this share of its pixels sees the dots at ≥ 2× the contrast threshold. On the
#: indoor test scenes the back wall and floor have ≤ 0.02 %, every object ≥ 1.6 %: the cut sits in the gap.
LIT_SHARE = 1e-3


def rebuild(folder: str, meta: dict):
    """(settings, view source, each object's kind) of a simulated recording: a preset scene from its
    ``meta.json`` settings, an unseen scene (``meta["scene"]`` names it) from :func:`unseen_settings`."""
    if "settings" not in meta:
        raise SystemExit(f"{folder}/meta.json has no 'settings': not a hybridstereo.sim recording")
    if isinstance(meta.get("scene"), str):
        name = meta["scene"]
        if name not in UNSEEN_SCENES:
            raise SystemExit(f"{folder}: scene {name!r} is neither a preset's nor one of {UNSEEN_SCENES}")
        settings, source = unseen_settings(name, seed=meta["seed"], duration_s=meta["duration_s"])
        return settings, source, [o.kind for o in unseen_scene(name, seed=meta["seed"])[0].objects]
    settings = SimulationSettings.from_dict(meta["settings"])
    kinds = [o["kind"] for o in meta.get("scene", {}).get("objects", [])]
    return settings, Simulator(settings).source, kinds


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args = parse_network_arguments(parser, argv)
    net, peers = networks(args)
    methods = ["seeded"] + list(peers)
    for folder in args.sequences:
        meta = json.loads((Path(folder) / "meta.json").read_text())
        settings, source, kinds = rebuild(folder, meta)
        if settings.rig.is_distorted:
            raise SystemExit(f"{folder}: a distorted rig's raw pixels are not the rectified ones; use a rectified recording")
        threshold = settings.camera.contrast_threshold
        seq = open_sequence(folder)
        window = label_window_us(seq)
        stats: dict[int, dict] = {}
        for i in range(max(0, len(seq) - args.labels), len(seq)):
            label = answers_at(seq, i, net, peers, window=window, f_mod=settings.projector.f_mod_hz)
            t, gt, seed, answers = label.t_us, label.gt, label.seed, label.answers
            view = source.sample(t * 1e-6)
            _, rendered = source.ground_truth(t * 1e-6, view)
            both = np.isfinite(gt) & np.isfinite(rendered)
            if not np.allclose(gt[both], rendered[both], rtol=0, atol=1 / 256):  # stored in 1/256 px
                raise SystemExit(f"{folder}: label {i}: the rebuilt scene's disparity differs from the "
                                 "recording's (a scene not built from its settings?)")
            image = paper_image(label.left, times_us=[t], window_us=window, normalize=False)[0]
            marked = ~np.all(image == 1.0, axis=0)  # the plain networks' input: white = no event in the bin
            contrast = np.log1p(view.projector[0] / np.maximum(view.ambient[0], 1e-9))
            surface = view.object_id[0]
            valid = np.isfinite(gt) & (gt > 0)
            for k in np.unique(surface[valid]):
                whole = surface == k
                on = valid & whole
                s = stats.setdefault(int(k), {"n": 0, "seeded_px": 0, "contrast": [], "bright": [],
                                              "depth_m": [], "marked": 0, "err": np.zeros(len(methods))})
                s["n"] += int(on.sum())
                s["seeded_px"] += int(np.isfinite(seed[on]).sum())
                s["marked"] += int(marked[on].sum())
                s["contrast"].append(float(np.percentile(contrast[whole], 99)))
                s["depth_m"].append(float(np.nanmedian(view.depth_m[0][on])))
                s["bright"].append(float(np.mean(contrast[whole] >= 2 * threshold)))
                s["err"] += [np.abs(a - gt)[on].sum() for a in answers]
        total_n = sum(s["n"] for s in stats.values())
        total_err = sum(s["err"][0] for s in stats.values())
        print(f"\n{folder} (last {args.labels} labels; event threshold {threshold:g})")
        print("| surface | share of pixels | dot contrast ln(1+P/A), p99 | pixels ≥ 2× threshold | event image marked | census_pattern density | EPE | share of the error |"
              + "".join(f" {name} EPE |" for name in peers))
        print("|---|---|---|---|---|---|---|---|" + "---|" * len(peers))
        for k, s in sorted(stats.items()):
            name = f"{kinds[k] if k < len(kinds) else 'object'} {k} at {np.median(s['depth_m']):.1f} m"
            epe = s["err"] / s["n"]
            print(f"| {name} | {s['n'] / total_n:.3f} | {np.mean(s['contrast']):.2f} | {np.mean(s['bright']):.4f} "
                  f"| {s['marked'] / s['n']:.3f} | {s['seeded_px'] / s['n']:.3f} "
                  f"| {epe[0]:.3f} | {s['err'][0] / total_err:.3f} |" + "".join(f" {e:.3f} |" for e in epe[1:]))
        for label, keep in (("lit", lambda s: np.mean(s["bright"]) >= LIT_SHARE),
                            ("not lit", lambda s: np.mean(s["bright"]) < LIT_SHARE)):
            chosen = [s for s in stats.values() if keep(s)]
            n = sum(s["n"] for s in chosen)
            if n == 0:
                print(f"{label}: no pixels")
                continue
            epe = sum(s["err"] for s in chosen) / n
            print(f"{label}: share {n / total_n:.3f}, dense EPE " + ", ".join(
                f"{m} {e:.3f}" for m, e in zip(methods, epe)))
        print("dense: " + ", ".join(f"{m} {e:.3f}" for m, e in
                                    zip(methods, sum(s["err"] for s in stats.values()) / total_n)))


if __name__ == "__main__":
    main()
