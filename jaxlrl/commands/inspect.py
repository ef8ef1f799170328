"""``jaxlrl inspect``: skeleton, takes and punches of CMU files or of the embedded dataset."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("inspect", help="show skeleton, frames and punches of motion data",
                              description="Inspect ASF/AMC takes (--asf/--amc) or the embedded dataset (--synthetic, "
                                          "the default).")
    p.add_argument("--asf", help="ASF skeleton file")
    p.add_argument("--amc", nargs="+", help="AMC take files")
    p.add_argument("--synthetic", action="store_true", help="inspect the embedded punching dataset")
    p.add_argument("--fps", type=float, default=120.0, help="frame rate of the AMC takes (default 120)")
    p.add_argument("--out", help="write the segmentation figure and stick-figure strips here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxlrl.errors import JaxlrlError
    from jaxlrl.motion import (count_punches, load_amc, load_asf, make_punching_dataset, punch_signals,
                               segment_punches, unwrap_root)

    if (args.asf is None) != (args.amc is None):
        raise JaxlrlError("give both --asf and --amc (or neither, for the embedded dataset)", field="--asf/--amc")
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    takes = []
    punches = []
    figures = []
    if args.asf is None or args.synthetic:
        ds = make_punching_dataset()
        sk = ds.skeleton
        source = "synthetic"
        for p, (s, lab) in enumerate(zip(ds.sequences(), ds.labels)):
            start = int(ds.seq_starts[p])
            punches.append({"hand": lab["hand"], "height": lab["pattern"], "start": start, "end": start + len(s),
                            "take": "synthetic"})
        takes.append({"name": "synthetic", "frames": ds.n_frames, "fps": ds.fps, "sequences": ds.n_sequences})
        if out is not None:
            from jaxlrl.viz.motion import plot_stick_figures

            import matplotlib.pyplot as plt

            fig, axes = plt.subplots(3, 1, figsize=(15, 9))
            for ax, pat in zip(axes, ("high", "middle", "low")):
                i = next(i for i, l in enumerate(ds.labels) if l["pattern"] == pat)
                plot_stick_figures(sk, ds.sequences()[i], n=10, ax=ax, title=f"{pat} punch ({ds.labels[i]['source']})")
            path = out / "synthetic_strips.png"
            fig.savefig(path, dpi=80)
            plt.close(fig)
            figures.append(str(path))
    else:
        source = "files"
        sk = load_asf(args.asf)
        for amc in args.amc:
            poses = unwrap_root(sk, load_amc(amc, sk))
            name = Path(amc).stem
            sig = punch_signals(sk, poses, args.fps)
            found = segment_punches(sk, poses, args.fps, take=name, signals=sig)
            takes.append({"name": name, "frames": int(len(poses)), "fps": args.fps})
            punches += [{"hand": p.hand, "height": p.height, "start": int(p.start), "end": int(p.end), "take": name,
                         "peak": int(p.peak)} for p in found]
            if out is not None:
                import matplotlib.pyplot as plt

                from jaxlrl.viz.motion import plot_segmentation, plot_stick_figures

                fig = plot_segmentation(sig, found, fps=args.fps, title=name)
                path = out / f"{name}_segmentation.png"
                fig.savefig(path, dpi=80)
                plt.close(fig)
                figures.append(str(path))
                if found:
                    p = found[0]
                    fig = plot_stick_figures(sk, poses[p.start:p.end], n=10,
                                             title=f"{name} {p.hand} {p.height} punch, frames {p.start}-{p.end}")
                    path = out / f"{name}_strip.png"
                    fig.savefig(path, dpi=80)
                    plt.close(fig)
                    figures.append(str(path))
    from jaxlrl.motion.segment import Punch

    counts = count_punches([Punch(p["hand"], p["height"], p["start"], p["end"], p["take"]) for p in punches])
    result = {
        "source": source,
        "skeleton": {"name": sk.name, "bones": len(sk.bones), "joints": sk.n_joints, "units": sk.length_unit,
                     "angle": sk.angle_unit},
        "channels": list(sk.channel_names),
        "frames": {t["name"]: t["frames"] for t in takes},
        "takes": takes,
        "punches": punches,
        "counts": counts,
        "figures": figures,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"skeleton {sk.name}: {len(sk.bones)} bones + root, {sk.n_channels} channels, units length "
          f"{sk.length_unit} angle {sk.angle_unit}")
    for b in sk.bones:
        print(f"  {b.name:<10} parent {b.parent:<10} len {b.length:7.3f}  dofs {' '.join(b.dofs) or '-'}")
    for t in takes:
        print(f"take {t['name']}: {t['frames']} frames at {t['fps']:g} fps")
    print(f"punches: {len(punches)}")
    for h in ("left", "right"):
        print(f"  {h:<5} " + "  ".join(f"{k} {v}" for k, v in counts[h].items()))
    for f in figures:
        print(f"wrote {f}")
    return 0
