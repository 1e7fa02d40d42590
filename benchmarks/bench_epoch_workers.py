"""What the loader's worker costs at each epoch start: a new worker per epoch against a kept one.

A loader worker holds what it has read: the sequences, their decoded frames and the edge
initialisations of the templates it has drawn. ``train()`` keeps its worker from epoch to epoch
(``persistent_workers``) rather than forking a new one every epoch, which would read and
simulate all of that again. This draws the batches of the real-video recipe (the shipped run's
pairs, frames for the teacher included) through one loader worker, with no network, for a few
epochs both ways, one after the other in one process, and prints the seconds each epoch's
batches took and the ratio. Epoch 0 is the same for both: its worker starts empty either way.
In training the worker runs beside the network, so its time shows only where it exceeds the
network's step (about 0.3 s for the ``fast`` preset with the teacher on this CPU).

    python benchmarks/bench_epoch_workers.py --data out/train_sim [--epochs 2] [--steps 1000]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import torch

from siamevent.threads import prefer_workqueue_threads
from siamevent.training.config import preset
from siamevent.training.distributed import DistributedContext
from siamevent.training.pairs import PairDataset, collate_pairs
from siamevent.training.trainer import EpochBatches

REPO_ROOT = Path(__file__).resolve().parents[1]
#: the shipped fast run's pair settings (src/siamevent/weights/fast/COMMAND.txt)
RECIPE = [
    "model.representation=count2", "model.input_norm=mean",
    "train.pairs.search_window_gt_interval=true", "train.pairs.max_gap_us=3000000",
    "train.pairs.max_search_density=0.15", "train.pairs.flip_prob=0.5", "train.pairs.search_event_dropout=0.5",
    "train.distill_target=response",
]


def epoch_seconds(dataset: PairDataset, epochs: int, steps: int, keep_worker: bool) -> list[float]:
    batches = EpochBatches(0, steps, 8, DistributedContext(rank=0, world_size=1, local_rank=0, device=torch.device("cpu")))
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=batches, collate_fn=collate_pairs, num_workers=1,
                                         persistent_workers=keep_worker)
    seconds = []
    for epoch in range(epochs):
        batches.epoch = epoch
        start = time.perf_counter()
        for _ in loader:
            pass
        seconds.append(time.perf_counter() - start)
    del loader
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO_ROOT / "out" / "train_sim",
                        help="simulated real-video dataset with splits.json (siamevent simulate ../shared/data/train)")
    parser.add_argument("--split", default="train")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=1000, help="batches of 8 pairs per epoch (default 1000)")
    parser.add_argument("--teacher", type=Path, default=REPO_ROOT / "src" / "siamevent" / "weights" / "siamfc" / "model.pt",
                        help="frames network whose crops the pairs carry, as the shipped run's (default: the shipped SiamFC)")
    args = parser.parse_args()
    prefer_workqueue_threads()  # as train() does: its loader workers are forked

    config = preset("fast").with_overrides([
        "train.source=dataset", f"train.data_dir={args.data}", f"train.data_split={args.split}", *RECIPE,
        f"train.epoch_size={8 * args.steps}", f"train.distill_from={args.teacher}",
    ])
    print(f"real-video pairs of the shipped run, {args.epochs} epochs of {args.steps} batches of 8, one loader "
          f"worker, no network; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    new = epoch_seconds(PairDataset(config), args.epochs, args.steps, keep_worker=False)
    kept = epoch_seconds(PairDataset(config), args.epochs, args.steps, keep_worker=True)
    header = f"{'epoch':<6} {'new worker s':>13} {'ms/batch':>9} {'kept worker s':>14} {'ms/batch':>9} {'new / kept':>11}"
    print(header)
    print("-" * len(header))
    for epoch, (a, b) in enumerate(zip(new, kept)):
        print(f"{epoch:<6} {a:>13.1f} {1e3 * a / args.steps:>9.1f} {b:>14.1f} {1e3 * b / args.steps:>9.1f} "
              f"{a / b:>10.2f}x")
    print(f"epochs 1-{args.epochs - 1}: a new worker per epoch takes {sum(new[1:]) / sum(kept[1:]):.2f}x the time "
          f"of the kept one; load average now {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
