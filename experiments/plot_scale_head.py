"""Plot a scale head's tracking: success against ``scale_head_lr``, and box size against GT size.

Left: the success score of each ``results.json`` of a sweep (one per ``scale_head_lr``, e.g. the
folders of ``experiments/tracker_variants.py``), with the tracker without the head as a line.
Right: for each named sequence, the tracked box's size over the GT box's (square root of the area
ratio) at every GT row, for each labelled folder of box files; 1 is the right size.

    python experiments/plot_scale_head.py --sweep 0.1=/work/out/s21/tre4/sh_lr01/results.json \\
        --baseline /work/out/s12/tre4/rd6to10/results.json --dataset /work/out/val_sim \\
        --sizes otb_carscale otb_jumping --boxes "without=/work/out/s12/tre4/rd6to10/siamevent" \\
        --out docs/img/session21_scale_head.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def success(path: Path) -> float:
    try:
        return float(json.loads(path.read_text())["trackers"]["siamevent"]["overall"]["success_score"])
    except (OSError, ValueError, KeyError) as exc:
        raise SystemExit(f"{path}: no siamevent success score ({exc})") from None


def labelled(items: list[str], what: str) -> list[tuple[str, Path]]:
    pairs = []
    for item in items:
        label, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"{what} {item!r}: expected LABEL=PATH")
        pairs.append((label, Path(path)))
    return pairs


def size_ratio(boxes_dir: Path, dataset: Path, name: str) -> np.ndarray:
    try:
        gt = np.loadtxt(dataset / name / "groundtruth_rect.txt", delimiter=",", ndmin=2)
        boxes = np.loadtxt(boxes_dir / f"{name}.txt", delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{name}: cannot read boxes or GT ({exc})") from None
    rows = min(len(gt), len(boxes))
    return np.sqrt(boxes[:rows, 2] * boxes[:rows, 3] / (gt[:rows, 2] * gt[:rows, 3]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sweep", nargs="+", required=True, help="LR=results.json, one per scale_head_lr")
    parser.add_argument("--sweep-label", default="with the scale head")
    parser.add_argument("--extra", nargs="*", default=[], help="LABEL@LR=results.json: single marked points")
    parser.add_argument("--baseline", type=Path, required=True, help="results.json of the tracker without the head")
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--sizes", nargs="+", required=True, help="sequences whose size ratio to draw")
    parser.add_argument("--boxes", nargs="+", required=True, help="LABEL=folder of NAME.txt box files")
    parser.add_argument("--title", default="Scale head (val)")
    parser.add_argument("--ylabel", default="success (TRE-4, val)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweep = sorted((float(lr), success(path)) for lr, path in labelled(args.sweep, "--sweep"))
    fig, axes = plt.subplots(1, 1 + len(args.sizes), figsize=(4.2 * (1 + len(args.sizes)), 3.6))
    ax = axes[0]
    ax.plot([lr for lr, _ in sweep], [s for _, s in sweep], "o-", label=args.sweep_label)
    for item in args.extra:
        label, sep, rest = item.partition("@")
        lr, sep2, path = rest.partition("=")
        if not (sep and sep2):
            raise SystemExit(f"--extra {item!r}: expected LABEL@LR=results.json")
        ax.plot([float(lr)], [success(Path(path))], "s", label=label)
    ax.axhline(success(args.baseline), color="grey", linestyle="--", label="without the head")
    ax.set_xscale("log")
    ax.set_xlabel("scale_head_lr")
    ax.set_ylabel(args.ylabel)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    for ax, name in zip(axes[1:], args.sizes):
        for label, folder in labelled(args.boxes, "--boxes"):
            ax.plot(size_ratio(folder, args.dataset, name), label=label)
        ax.axhline(1.0, color="black", linewidth=0.8)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("GT row")
        ax.set_ylabel("box size / GT size")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(args.title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.stem + ".tmp" + args.out.suffix)
    fig.savefig(tmp, dpi=110)
    tmp.replace(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
