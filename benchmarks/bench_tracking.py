"""Tracking speed on one fixed generated sequence, every variant in the same run.

For each config (``fast``, ``paper``) and backend (``torch``, ``onnx``) it prints

* ``pipeline``: events -> box per update (windowing, edge detector, embedding,
  network, response post-processing), with and without the edge detector, and without the
  search reach (``search_reach_us``) where the preset has one;
* ``embedded``: the same updates from already-embedded search tensors
  (network + post-processing only);
* ``bare forward``: the network alone (search backbone + correlation) on the
  very same tensors;
* the ratio pipeline / bare forward (edge detector off, so both do the same updates).

fps = timed updates / their wall time; ``med`` is the median update's wall time;
``cpu`` is the process CPU time per update (all threads), which a machine shared
with other jobs inflates far less than wall time. Weights are the shipped ones
when present, otherwise random (speed does not depend on values).

    python benchmarks/bench_tracking.py [--frames 50] [--configs fast paper] [--backends torch onnx] [--threads 2]
                                        [--checkpoints RUN/model.pt ...] [--tracker-set KEY=VALUE ...]

``--checkpoints`` adds rows for other networks (a wider one, say), each tracked with the `fast`
tracker preset, in the same run as the shipped ones; ``--tracker-set`` changes that preset for
those rows only, as ``siamevent track --tracker-set`` does (``motion_compensation=true``, say).

The speed bar of ``siamevent track``: the shipped default (the ``fast`` preset with its shipped
weights, online filter on, edge detector judging the search reach) against two baselines (the same
with the edge detector judging each update's own window, the default before the reach, and the
same without the online filter) on a held-out sequence, ``--steps`` updates every ``--every-ms`` from its first GT row,
start-up removed (weights loaded before the clock starts, the first updates not timed). The two
alternate ``--rounds`` times, so a load that changes during the run hits both alike:

    python benchmarks/bench_tracking.py --track-bar SEQUENCE_DIR [--steps 300] [--every-ms 10] [--rounds 2]
"""

from __future__ import annotations

import argparse

import numba
import torch

from siamevent.scenes.generator import SceneConfig, generate_scene
from siamevent.errors import CheckpointError
from siamevent.evaluation.speed import (
    WARMUP_UPDATES,
    record_search_tensors,
    timed_calls,
    timed_updates,
)
from siamevent.models import SiamEventNet
from siamevent.models.checkpoint import load_network
from siamevent.tracking.config import parse_tracker_overrides, tracker_preset
from siamevent.tracking.pretrained import load_pretrained
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from siamevent.training.config import preset

SCENE_SEED = 3


def network(config: str):
    try:
        net, model_config = load_pretrained(config)
        return net, model_config, "shipped"
    except CheckpointError:
        torch.manual_seed(0)
        model_config = preset(config).model
        return SiamEventNet(model_config).eval(), model_config, "random"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=50, help="GT rows to track (50 Hz; default 50)")
    parser.add_argument("--configs", nargs="+", default=["fast", "paper"], choices=["fast", "paper"])
    parser.add_argument("--backends", nargs="+", default=["torch", "onnx"], choices=["torch", "onnx"])
    parser.add_argument("--threads", type=int, default=2, help="threads for torch, numba and onnxruntime (default 2)")
    parser.add_argument("--checkpoints", nargs="*", default=[], metavar="PT",
                        help="also time these networks, with the fast tracker preset")
    parser.add_argument("--tracker-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the fast preset for the --checkpoints rows (repeatable)")
    parser.add_argument("--track-bar", metavar="SEQUENCE_DIR", default=None,
                        help="time only the shipped default against its baselines on this held-out sequence")
    parser.add_argument("--steps", type=int, default=300, help="--track-bar: updates (default 300)")
    parser.add_argument("--every-ms", type=float, default=10.0, help="--track-bar: update interval (default 10)")
    parser.add_argument("--rounds", type=int, default=2, help="--track-bar: alternating runs of each (default 2)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    numba.set_num_threads(args.threads)
    if args.track_bar:
        track_bar(args.track_bar, args.steps, args.every_ms, args.rounds, args.threads)
        return

    scene = generate_scene(SceneConfig(duration_us=int(args.frames * 20_000), blur_ns=()), SCENE_SEED)
    stream, box, timestamps = scene.events, scene.boxes[0], scene.timestamps_us[: args.frames + 1]
    print(f"scene seed {SCENE_SEED}: {len(stream)} events, {stream.width}x{stream.height}, "
          f"{len(timestamps) - 1} updates (first {WARMUP_UPDATES} not timed); {args.threads} thread(s)")
    checkpoint_overrides = parse_tracker_overrides(args.tracker_set)
    networks = [(config, *network(config), {}) for config in args.configs]
    networks += [("fast", *load_network(path), path, checkpoint_overrides) for path in args.checkpoints]
    for config, net, model_config, origin, overrides in networks:
        for backend in args.backends:
            changed = "".join(f", {key}={value}" for key, value in overrides.items())
            print(f"{config} / {backend} ({origin} weights, {model_config.exemplar_size}/"
                  f"{model_config.instance_size} px, width x{model_config.width_mult}, "
                  f"{tracker_preset(config).num_scales} scale(s){changed})")
            options = {"backend": backend, "num_threads": args.threads, **overrides}
            with_edges = SiamEventTracker(net, model_config, tracker_preset(config, **options))
            edge_timing = timed_updates(with_edges, stream, box, timestamps)
            tracker = SiamEventTracker(net, model_config, tracker_preset(config, **{**options, "edge_detector": False}))
            calls = record_search_tensors(tracker)
            pipeline = timed_updates(tracker, stream, box, timestamps)
            embedded = timed_calls(tracker.locator.locate, calls)
            bare = timed_calls(tracker.locator.responses, [(c[0],) for c in calls])
            print(edge_timing.row("pipeline, edge detector on",
                                  f"({with_edges.num_skipped} of {with_edges.num_updates} skipped)"))
            if tracker_preset(config).search_reach_us:
                no_reach = SiamEventTracker(net, model_config, tracker_preset(config, **{**options, "search_reach_us": 0}))
                print(timed_updates(no_reach, stream, box, timestamps).row("pipeline, without the search reach"))
            print(pipeline.row("pipeline, edge detector off"))
            print(embedded.row("embedded input only"))
            print(bare.row("bare forward"))
            print(f"  ratio pipeline / bare forward: wall {pipeline.wall_s.mean() / bare.wall_s.mean():.3f} "
                  f"(medians {pipeline.median_ms / bare.median_ms:.3f}), "
                  f"cpu {pipeline.cpu_s.mean() / bare.cpu_s.mean():.3f}")


def track_bar(sequence_dir: str, steps: int, every_ms: float, rounds: int, threads: int) -> None:
    import os

    import numpy as np

    from siamevent.data.sequence import Sequence
    from siamevent.times import timestamps_every

    sequence = Sequence(sequence_dir, stream_events=True)
    start = int(sequence.timestamps_us[0])
    timestamps = timestamps_every(start, start + int(steps * every_ms * 1000), every_ms)[: steps + 1]
    variants = (("default (fast)", {}),
                ("baseline (fast, edge detector on the own window)", {"edge_detector_reach": False}),
                ("baseline (fast, no online filter)", {"online_filter_weight": 0.0}))
    trackers = [(label, SiamEventTracker.from_pretrained("fast", num_threads=threads, **overrides))
                for label, overrides in variants]
    print(f"{sequence.path.name}: {len(timestamps) - 1} updates every {every_ms:g} ms (first {WARMUP_UPDATES} "
          f"not timed), {threads} thread(s), load average {os.getloadavg()[0]:.2f}")
    timings = {label: [] for label, _ in trackers}
    for _ in range(rounds):
        for label, tracker in trackers:
            timing = timed_updates(tracker, sequence.events(), sequence.init_box, timestamps)
            timings[label].append(timing)
            print(timing.row(label, f"({tracker.num_skipped} of {tracker.num_updates} updates skipped)"))
    for label, runs in timings.items():
        wall = np.concatenate([t.wall_s for t in runs])
        cpu = np.concatenate([t.cpu_s for t in runs])
        fps = len(wall) / wall.sum()
        # CPU time per update is what other jobs on a shared machine inflate least
        print(f"  {label}: {fps:.1f} fps over {rounds} run(s), {'meets' if fps >= 30 else 'misses'} the 30 fps "
              f"bar; CPU {1000 * cpu.mean():.2f} ms/update, {len(cpu) / cpu.sum():.1f} updates per CPU second")
    print(f"  load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
