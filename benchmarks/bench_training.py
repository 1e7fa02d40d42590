"""Training throughput on real-video pairs: pairs/s and where a step's time goes.

For each representation it times, in one process and one thread of data work,

* ``data``: drawing a batch of pairs (sequence lookup, edge initialisation of the
  template, event crops, the density cap) and collating it, with the edge-initialisation
  cache cold (new template rows: the first pass over a split) and warm (the steady state);
* ``network``: embedding the crops, forward, balanced loss, backward and the SGD step;

and prints pairs/s, the data share of a step (target: at most 25 %) and the CPU
seconds of each part (process time, all threads), which a shared machine inflates
far less than wall time. The ``reload`` row draws the same pairs from a source that
re-reads each pair's ``events.h5`` (what the old 8-sequence cache did for most pairs
of a 43-sequence split), for the ratio against today's in-memory source.

    python benchmarks/bench_training.py --data out/train_sim [--steps 12] [--batch 8] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from pathlib import Path

import torch

from siamevent.models import SiamEventNet
from siamevent.threads import prefer_workqueue_threads
from siamevent.training.config import ExperimentConfig, preset
from siamevent.training.losses import balanced_logistic_loss
from siamevent.training.pairs import DatasetSource, PairSampler, collate_pairs
from siamevent.training.trainer import PairForward

REPO_ROOT = Path(__file__).resolve().parents[1]
#: the pair settings of the real-video runs (docs/training.md, "Real video")
REAL_PAIRS = [
    "train.pairs.search_window_gt_interval=true",
    "train.pairs.max_gap_us=3000000",
    "train.pairs.max_search_density=0.15",
]


class ReloadingSource(DatasetSource):
    """Reads the sequence of every pair from disk again, as a cache far smaller than the split did."""

    def track(self, key):
        self._tracks.clear()
        return super().track(key)


def real_config(data: Path, split: str, representation: str, batch: int,
                precompute_edges: bool = False) -> ExperimentConfig:
    return preset("fast").with_overrides([
        "train.source=dataset", f"train.data_dir={data}", f"train.data_split={split}",
        f"model.representation={representation}", f"train.batch_size={batch}", *REAL_PAIRS,
        f"train.pairs.precompute_edge_init={str(precompute_edges).lower()}",
        # the fast preset's input normalisation is for event crops; a frames network takes none
        *(["model.input_norm=none"] if representation == "frames" else []),
    ])


def clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def measure(config: ExperimentConfig, sampler: PairSampler, steps: int, first_index: int) -> dict:
    torch.manual_seed(0)
    net = SiamEventNet(config.model)
    model = PairForward(net).train()
    optimizer = torch.optim.SGD(net.parameters(), lr=1e-3, momentum=0.9)
    batch_size = config.train.batch_size
    data_wall = data_cpu = net_wall = net_cpu = 0.0
    for step in range(steps + 1):  # step 0 warms up numba and torch and is not counted
        wall, cpu = clock()
        batch = collate_pairs([sampler.pair(0, first_index + step * batch_size + j) for j in range(batch_size)])
        wall2, cpu2 = clock()
        loss = balanced_logistic_loss(model(batch), config.train.label_radius)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        wall3, cpu3 = clock()
        if step:
            data_wall += wall2 - wall
            data_cpu += cpu2 - cpu
            net_wall += wall3 - wall2
            net_cpu += cpu3 - cpu2
    pairs = steps * batch_size
    return {
        "pairs_s": pairs / (data_wall + net_wall),
        "data_share": data_wall / (data_wall + net_wall),
        "data_ms": 1e3 * data_wall / steps,
        "net_ms": 1e3 * net_wall / steps,
        "data_cpu_ms": 1e3 * data_cpu / steps,
        "net_cpu_ms": 1e3 * net_cpu / steps,
    }


def preload(sampler: PairSampler) -> float:
    """Read every sequence of the split once (the in-memory source's one-off cost)."""
    start = time.perf_counter()
    for key in range(len(sampler.source.dataset)):
        sampler.source.track(key)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO_ROOT / "out" / "train_sim",
                        help="simulated real-video dataset with splits.json (siamevent simulate ../shared/data/train)")
    parser.add_argument("--split", default="train")
    parser.add_argument("--steps", type=int, default=12, help="timed steps per row (default 12)")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--representations", nargs="+", default=["count2", "est", "frames"])
    parser.add_argument("--no-precompute", dest="precompute", action="store_false",
                        help="skip the row with train.pairs.precompute_edge_init (new pairs, edges simulated up front)")
    parser.add_argument("--reload-steps", type=int, default=2,
                        help="timed steps of the reloading source (slow; default 2, 0 skips it)")
    args = parser.parse_args()
    prefer_workqueue_threads()  # as train() does: its loader workers are forked
    torch.set_num_threads(args.threads)

    print(f"fast preset, batch {args.batch}, {args.threads} torch threads, data in the training process; "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    header = (f"{'representation':<16} {'pairs':<9} {'pairs/s':>8} {'data share':>10} {'data ms':>8} "
              f"{'net ms':>8} {'data cpu ms':>11} {'net cpu ms':>10}")
    print(header)
    print("-" * len(header))
    rows = {}
    for representation in args.representations:
        config = real_config(args.data, args.split, representation, args.batch)
        sampler = PairSampler(config)
        seconds = preload(sampler)
        # cold: pairs never seen before, so every template's edge initialisation is simulated;
        # warm: the same pairs again, their templates cached, as every pair is once the cache
        # holds each GT row of the split (about 7,000 rows, well inside EDGE_CACHE_SIZE)
        for source in ("cold", "warm"):
            result = measure(config, sampler, args.steps, first_index=10_000)
            rows[(representation, source)] = result
            print(f"{representation:<16} {source:<9} {result['pairs_s']:>8.2f} {result['data_share']:>9.1%} "
                  f"{result['data_ms']:>8.0f} {result['net_ms']:>8.0f} {result['data_cpu_ms']:>11.0f} "
                  f"{result['net_cpu_ms']:>10.0f}")
        print(f"{'':<16} (one-off: read {len(sampler.source.dataset)} sequences in {seconds:.0f} s; "
              f"peak RSS so far {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.1f} GiB)")
    if args.precompute:
        # train.pairs.precompute_edge_init: every row's edges simulated when its sequence is read
        representation = args.representations[0]
        config = real_config(args.data, args.split, representation, args.batch, precompute_edges=True)
        sampler = PairSampler(config)
        start = time.perf_counter()
        for key in range(len(sampler.source.dataset)):
            sampler.precompute_edge_init(sampler.source.track(key))
        seconds = time.perf_counter() - start
        result = measure(config, sampler, args.steps, first_index=30_000)
        rows_key = (representation, "precomp")
        rows[rows_key] = result
        print(f"{representation:<16} {'precomp':<9} {result['pairs_s']:>8.2f} {result['data_share']:>9.1%} "
              f"{result['data_ms']:>8.0f} {result['net_ms']:>8.0f} {result['data_cpu_ms']:>11.0f} "
              f"{result['net_cpu_ms']:>10.0f}   (one-off: read and simulate every row's edges in {seconds:.0f} s; "
              f"peak RSS so far {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.1f} GiB)")
    if args.reload_steps:
        representation = args.representations[0]
        config = real_config(args.data, args.split, representation, args.batch)
        reload = measure(config, PairSampler(config, ReloadingSource(config, args.data, args.split)),
                         args.reload_steps, first_index=20_000)
        print(f"{representation:<16} {'reload':<9} {reload['pairs_s']:>8.2f} {reload['data_share']:>9.1%} "
              f"{reload['data_ms']:>8.0f} {reload['net_ms']:>8.0f} {reload['data_cpu_ms']:>11.0f} "
              f"{reload['net_cpu_ms']:>10.0f}")
        cold = rows[(representation, "cold")]
        print(f"\nin-memory source (cold) vs reloading each pair ({representation}): "
              f"{cold['pairs_s'] / reload['pairs_s']:.1f}x the pairs/s, data time "
              f"{reload['data_ms'] / cold['data_ms']:.0f}x lower per step")
    for source in ("cold", "warm", "precomp"):
        shares = [r["data_share"] for (_, s), r in rows.items() if s == source]
        if not shares:
            continue
        worst = max(shares)
        print(f"largest data share, {source}: {worst:.1%} (target <= 25%: "
              f"{'met' if worst <= 0.25 else 'NOT met'})")


if __name__ == "__main__":
    main()
