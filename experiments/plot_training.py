"""Training curves as PNG: the loss (mean over a sliding window of steps) and the ``val``
success score against steps, one line per run, read from each run's ``train_log.jsonl``.

    python experiments/plot_training.py --runs LABEL=RUN_DIR [LABEL=RUN_DIR ...] --out docs/img/curves.png \\
        [--window 50] [--title TEXT]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from siamevent.io_utils import atomic_path  # noqa: E402


def read_log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines() if line.strip()]


def running_mean(values: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(values)))
    kernel = np.ones(window) / window
    return np.convolve(values, kernel, mode="valid")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", required=True, metavar="LABEL=RUN_DIR")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--window", type=int, default=50, help="steps in the loss's running mean (default 50)")
    parser.add_argument("--title", default="")
    args = parser.parse_args()

    figure, (loss_axis, val_axis) = plt.subplots(1, 2, figsize=(11, 4))
    for item in args.runs:
        label, _, run = item.partition("=")
        run, _, offset = run.partition("@")
        shift = int(offset) if offset else 0
        records = read_log(Path(run))
        steps = np.array([r["step"] for r in records]) + shift
        losses = np.array([r["loss"] for r in records])
        smooth = running_mean(losses, args.window)
        line, = loss_axis.plot(steps[len(steps) - len(smooth):], smooth, label=label)
        validated = [r for r in records if "val_success" in r]
        if validated:
            val_axis.plot([r["step"] + shift for r in validated], [r["val_success"] for r in validated], "o-",
                          color=line.get_color(), label=label)
    loss_axis.set(xlabel="step", ylabel=f"training loss (mean of {args.window} steps)", title="loss")
    val_axis.set(xlabel="step", ylabel="val success score", title="validation (val split, tracked)")
    for axis in (loss_axis, val_axis):
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    if args.title:
        figure.suptitle(args.title)
    figure.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        figure.savefig(tmp, dpi=110, format="png")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
