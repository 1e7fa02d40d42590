"""What the loader's workers cost at each epoch start: new workers per epoch against kept ones.

A loader worker holds what it has read: the sequences, their decoded frames and the edge
initialisations of the templates. ``train()`` keeps its workers from epoch to epoch
(``persistent_workers``); before session 15 every epoch forked a new worker, which read all
of it again, so the first steps of every epoch ran slower. This runs the real-video recipe
(with the frames teacher, as the shipped run) for a few short epochs both ways, one after the
other in one process, and prints the seconds per step of each epoch and the ratio of the two.
The first epoch is the same for both: its worker starts empty either way.

    python benchmarks/bench_epoch_workers.py --data ../out/train_sim [--epochs 3] [--steps 150]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import tempfile
from pathlib import Path
from unittest import mock

import torch

from siamevent.training.config import preset
from siamevent.training.trainer import train

REPO_ROOT = Path(__file__).resolve().parents[1]
#: the shipped fast run's pair and loss settings (src/siamevent/weights/fast/COMMAND.txt)
RECIPE = [
    "model.representation=count2", "model.input_norm=mean",
    "train.pairs.search_window_gt_interval=true", "train.pairs.max_gap_us=3000000",
    "train.pairs.max_search_density=0.15", "train.label_sigma=1", "train.pairs.flip_prob=0.5",
    "train.pairs.search_event_dropout=0.5", "train.distill_target=response",
]


def epoch_seconds_per_step(log_path: Path, steps: int) -> list[float]:
    """Wall seconds per step of each epoch, from the ``time`` of the run's log."""
    times = [json.loads(line)["time"] for line in log_path.read_text().splitlines()]
    ends = [0.0] + times[steps - 1::steps]
    return [(b - a) / steps for a, b in zip(ends, ends[1:])]


def run(config, out_dir: Path, keep_workers: bool, steps: int) -> list[float]:
    real_loader = torch.utils.data.DataLoader
    loader = real_loader if keep_workers else functools.partial(real_loader, persistent_workers=False)
    with mock.patch("torch.utils.data.DataLoader", loader):
        train(config, out_dir, progress=False)
    return epoch_seconds_per_step(out_dir / "train_log.jsonl", steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO_ROOT.parent / "out" / "train_sim",
                        help="simulated real-video dataset with splits.json (siamevent simulate ../shared/data/train)")
    parser.add_argument("--split", default="train")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--steps", type=int, default=150, help="steps of 8 pairs per epoch (default 150)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--teacher", type=Path, default=REPO_ROOT / "src" / "siamevent" / "weights" / "siamfc" / "model.pt",
                        help="frames network for response distillation, as the shipped run (default: the shipped SiamFC)")
    args = parser.parse_args()

    config = preset("fast").with_overrides([
        "train.source=dataset", f"train.data_dir={args.data}", f"train.data_split={args.split}", *RECIPE,
        f"train.epochs={args.epochs}", f"train.epoch_size={8 * args.steps}", "train.batch_size=8",
        "train.num_workers=1", f"train.num_threads={args.threads}", f"train.distill_from={args.teacher}",
        f"train.checkpoint_every_steps={args.epochs * args.steps}",
    ])
    print(f"fast preset, real-video recipe with the frames teacher, {args.epochs} epochs of {args.steps} steps, "
          f"1 loader worker, {args.threads} torch threads; {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        new = run(config, Path(tmp) / "new", keep_workers=False, steps=args.steps)
        kept = run(config, Path(tmp) / "kept", keep_workers=True, steps=args.steps)
    header = f"{'epoch':<6} {'new workers s/step':>19} {'kept workers s/step':>20} {'new / kept':>11}"
    print(header)
    print("-" * len(header))
    for epoch, (a, b) in enumerate(zip(new, kept)):
        print(f"{epoch:<6} {a:>19.3f} {b:>20.3f} {a / b:>10.2f}x")
    later_new, later_kept = sum(new[1:]), sum(kept[1:])
    print(f"epochs 1-{args.epochs - 1}: {later_new / later_kept:.2f}x the time per step with new workers; "
          f"load average now {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
