"""Table III on real video: the embeddings (and input normalisations) at one equal budget, scored on ``val``.

Every variant is the ``fast`` network trained by exactly the same command on the same
real-video pairs (the ``train`` split, GT-interval search windows, the tracker's density
cap), from the same start (the backbone and head of the SiamFC frames network trained on
those videos, ``--init-backbone``), for the same number of steps; only
``model.representation`` / ``model.input_norm`` differ (and, for the variants that test
them, the start or the training density cap: see ``VARIANTS``). The score is the best ``val``
success of the run, tracked with the ``fast`` tracker preset (``--val``). The test videos
are never used.

Runs that already finished are read back, an interrupted one is resumed, so the
script can be restarted at any time:

    python experiments/table3_real.py --data out/train_sim --init-backbone runs/siamfc_real/best.pt \\
        --out runs/table3_real [--steps 300] [--variants count1 count2 voxel2 est count2-mean ...]
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
#: the pair settings every real-video run shares (docs/training.md, "Real video")
REAL_PAIR_SETTINGS = (
    "train.pairs.search_window_gt_interval=true",
    "train.pairs.max_gap_us=3000000",
    "train.pairs.max_search_density=0.15",
)
PAIRS_PER_STEP = 8
SHIPPED_FAST = REPO_ROOT / "src" / "siamevent" / "weights" / "fast" / "model.pt"
#: name -> (settings beyond the shared ones, start: "siamfc" = --init-backbone, "scratch", or a checkpoint).
#: Every variant names its input normalisation, so that a variant means the same run whenever it
#: is rerun, whatever the preset's default.
#: the `fast` preset's network; most variants change one thing of it
COUNT2_MEAN = ["model.representation=count2", "model.input_norm=mean"]


def decay_windows(window_us: int) -> list[str]:
    """Pair and validation windows of ``window_us`` for the leaky integration (decay2), uncapped."""
    return ["train.pairs.search_window_gt_interval=false", f"train.pairs.search_window_us={window_us}",
            f"train.pairs.max_overlap_us={window_us}", "train.pairs.max_search_density=0",
            "val:window_mode=duration", f"val:window_duration_us={window_us}", "val:max_search_density=0"]


VARIANTS = {
    "count1": (["model.input_norm=none", "model.representation=count1"], "siamfc"),
    "count2": (["model.input_norm=none", "model.representation=count2"], "siamfc"),
    "voxel2": (["model.input_norm=none", "model.representation=voxel2"], "siamfc"),
    "est": (["model.input_norm=none", "model.representation=est"], "siamfc"),
    "count2-mean": (COUNT2_MEAN, "siamfc"),
    # the same run with other pair seeds: how far val success moves with the draw of pairs alone
    "count2-mean-seed1": ([*COUNT2_MEAN, "train.seed=1"], "siamfc"),
    "count2-mean-seed2": ([*COUNT2_MEAN, "train.seed=2"], "siamfc"),
    # augmentation: left-right flips of whole pairs, and up to half the search events dropped
    "count2-mean-aug": ([*COUNT2_MEAN, "train.pairs.flip_prob=0.5",
                         "train.pairs.search_event_dropout=0.5"], "siamfc"),
    "count1-mean": (["model.representation=count1", "model.input_norm=mean"], "siamfc"),
    "count2-log": (["model.representation=count2", "model.input_norm=log"], "siamfc"),
    "count2-scratch": (["model.input_norm=none", "model.representation=count2"], "scratch"),
    "count2-mean-mix50": ([*COUNT2_MEAN, "train.procedural_fraction=0.5"], "siamfc"),
    # twice the width (conv5: 128 channels), so no start from the quarter-width frames network;
    # the response scale halves with the doubled feature count, as the fast preset's comment explains
    "count2-mean-w05-scratch": ([*COUNT2_MEAN, "model.width_mult=0.5",
                                 "model.head_scale=0.005"], "scratch"),
    # trained without the density cap, so validated without it too
    "count2-nocap": (["model.input_norm=none", "model.representation=count2", "train.pairs.max_search_density=0",
                      "val:max_search_density=0"], "siamfc"),
    "count2-mean-nocap": ([*COUNT2_MEAN, "train.pairs.max_search_density=0", "val:max_search_density=0"], "siamfc"),
    # the time surface: its values are bounded, so it is tried without normalisation too
    "surface2": (["model.input_norm=none", "model.representation=surface2"], "siamfc"),
    "surface2-mean": (["model.representation=surface2", "model.input_norm=mean"], "siamfc"),
    # the template is the first frame's crop through the frames network's own (frozen) backbone
    "count2-mean-frametpl": ([*COUNT2_MEAN, "model.template_input=frames"], "siamfc"),
    # the edge initialisation's sweep floored at 2 px, in the pairs and in the validating tracker
    "count2-mean-sweep2": ([*COUNT2_MEAN, "train.pairs.edge_init_min_shift_px=2",
                            "val:edge_init_min_shift_px=2"], "siamfc"),
    # the leaky integration over windows of three time constants (100 ms: 300 ms windows), read at
    # the window's end, in the pairs and in the validating tracker; no density cap, the decay does its work
    "decay2-mean": (["model.representation=decay2", "model.input_norm=mean", *decay_windows(300_000)], "siamfc"),
    # a fifth of the pairs negative: the search region away from the target, every cell background
    "count2-mean-neg20": ([*COUNT2_MEAN, "train.pairs.negative_fraction=0.2"], "siamfc"),
    "count2-mean-neg20-seed1": ([*COUNT2_MEAN, "train.pairs.negative_fraction=0.2", "train.seed=1"], "siamfc"),
    "count2-mean-neg40": ([*COUNT2_MEAN, "train.pairs.negative_fraction=0.4"], "siamfc"),
    # the frames network's deeper layers kept as they are (weights frozen, BatchNorm statistics free):
    # only the first layers learn to read events, the rest keep what the frames taught them
    "count2-mean-freeze35": ([*COUNT2_MEAN, "train.frozen_layers=[backbone.conv3,backbone.conv4,backbone.conv5]"],
                             "siamfc"),
    "count2-mean-freeze35-seed1": ([*COUNT2_MEAN, "train.frozen_layers=[backbone.conv3,backbone.conv4,backbone.conv5]",
                                   "train.seed=1"], "siamfc"),
    "count2-mean-freeze25": ([*COUNT2_MEAN,
                              "train.frozen_layers=[backbone.conv2,backbone.conv3,backbone.conv4,backbone.conv5]"],
                             "siamfc"),
    # a tighter positive disc: R = 3 cells (the paper's) is 24 px of the 223 px search crop, about
    # 0.4 target sizes, and any peak inside it costs nothing; one-step updates (experiments/one_step.py)
    # land 0.2 target sizes off where the frames network lands within 0.05
    "count2-mean-r1": ([*COUNT2_MEAN, "train.label_radius=1"], "siamfc"),
    "count2-mean-r2": ([*COUNT2_MEAN, "train.label_radius=2"], "siamfc"),
    "count2-mean-r1-seed1": ([*COUNT2_MEAN, "train.label_radius=1", "train.seed=1"], "siamfc"),
    "count2-mean-r05": ([*COUNT2_MEAN, "train.label_radius=0.5"], "siamfc"),
    # the shipped weights trained on with the centre cell alone as the target
    "shipped-r05": ([*COUNT2_MEAN, "train.label_radius=0.5"], str(SHIPPED_FAST)),
    # (run from earlier weights, which SHIPPED_FAST then named)
    "shipped-r1": ([*COUNT2_MEAN, "train.label_radius=1"], str(SHIPPED_FAST)),
    # soft Gaussian labels of sigma 1 and 0.7 cells instead of a disc
    "count2-mean-g1": ([*COUNT2_MEAN, "train.label_sigma=1"], "siamfc"),
    "count2-mean-g07": ([*COUNT2_MEAN, "train.label_sigma=0.7"], "siamfc"),
    # from the shipped weights: R = 1 on, with and without the flips and search-event dropout
    "stage3-r1": ([*COUNT2_MEAN, "train.label_radius=1"], str(SHIPPED_FAST)),
    "stage3-g1": ([*COUNT2_MEAN, "train.label_sigma=1"], str(SHIPPED_FAST)),
    "stage3-r1-aug": ([*COUNT2_MEAN, "train.label_radius=1", "train.pairs.flip_prob=0.5",
                       "train.pairs.search_event_dropout=0.5"], str(SHIPPED_FAST)),
    # search events warped to the window's end along the sharpest global motion (contrast maximisation)
    "count2-mean-mc": ([*COUNT2_MEAN, "train.pairs.motion_compensation=true", "val:motion_compensation=true"],
                       "siamfc"),
    "count2-mean-mc-seed1": ([*COUNT2_MEAN, "train.pairs.motion_compensation=true", "val:motion_compensation=true",
                              "train.seed=1"], "siamfc"),
    # the leaky integration's search against the first frame's crop through a frames backbone of its own,
    # trained too: the reconstruction looks like an image, so match it against one
    "decay2-mean-frametpl": (["model.representation=decay2", "model.input_norm=mean", "model.template_input=frames",
                              "train.train_template_backbone=true", *decay_windows(300_000)], "siamfc"),
    # the edge initialisation swept 3 px at least, over 300 ms: a template integrated like the search
    "decay2-mean-sweep3": (["model.representation=decay2", "model.input_norm=mean", *decay_windows(300_000),
                            "train.pairs.template_window_us=300000", "train.pairs.edge_init_min_shift_px=3",
                            "val:template_window_us=300000", "val:edge_init_min_shift_px=3"], "siamfc"),
    "decay2-mean-30ms": (["model.representation=decay2", "model.input_norm=mean", "model.decay_us=30000",
                          *decay_windows(100_000)], "siamfc"),
    # the shipped network trained on with event templates (the events before the template row), validated
    # on events alone (no edge initialisation: the tracker takes its template from the first window)
    "shipped-evtpl": ([*COUNT2_MEAN, "train.pairs.edge_init=false", "val:edge_init=false"], str(SHIPPED_FAST)),
    "est-shipped": (["model.input_norm=none", "model.representation=est"], str(SHIPPED_FAST)),
    # distilled from the frames network it starts from (train.distill_from is set to --init-backbone)
    "count2-distill": (["model.input_norm=none", "model.representation=count2", "DISTILL"], "siamfc"),
    "count2-mean-distill": ([*COUNT2_MEAN, "DISTILL"], "siamfc"),
    # soft targets: the frames network's response maps on the pair's frame crops
    "count2-mean-rdistill": ([*COUNT2_MEAN, "DISTILL",
                              "train.distill_target=response"], "siamfc"),
}
DEFAULT_VARIANTS = ("count1", "count2", "voxel2", "est")


def train_command(variant: str, args: argparse.Namespace, out: Path) -> list[str]:
    command = [
        "siamevent", "train", "--config", "fast", "--out", str(out), "--data", str(args.data), "--split", "train",
        "--val", str(args.data), "--val-split", "val", "--val-every", str(args.val_every),
        "--epochs", "1", "--epoch-size", str(args.steps * PAIRS_PER_STEP),
        "--set", f"train.lr_initial={args.lr}", "--set", f"train.lr_final={args.lr}",
        "--set", "train.num_workers=1", "--set", f"train.num_threads={args.threads}", "--no-progress",
    ]
    settings, start = VARIANTS[variant]
    if start == "siamfc":
        command += ["--init-backbone", str(args.init_backbone)]
    elif start != "scratch":
        command += ["--init-weights", start]
    for setting in (*REAL_PAIR_SETTINGS, *settings):  # a variant's own settings come last and win
        if setting.startswith("val:"):  # a TrackerConfig field of the validating tracker
            command += ["--val-tracker-set", setting.removeprefix("val:")]
            continue
        if setting == "DISTILL":
            setting = f"train.distill_from={args.init_backbone}"
        command += ["--set", setting]
    return command


def read_run(out: Path) -> dict | None:
    log = out / "train_log.jsonl"
    if not (out / "model.pt").is_file() or not log.is_file():
        return None
    records = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    validated = [r for r in records if "val_success" in r]
    best = max(validated, key=lambda r: r["val_success"])
    last = records[-1]
    tail = records[-50:]
    return {
        "best_val": best["val_success"], "best_step": best["step"], "final_val": validated[-1]["val_success"],
        "steps": last["step"], "train_s": last["time"], "loss_last50": sum(r["loss"] for r in tail) / len(tail),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="simulated ../shared/data/train with splits.json")
    parser.add_argument("--init-backbone", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS), choices=sorted(VARIANTS),
                        help="variants to train and score (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--val-every", type=int, default=150)
    parser.add_argument("--lr", type=float, default=0.005)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()

    args.out.mkdir(parents=True, exist_ok=True)
    for variant in args.variants:
        out = args.out / variant
        if read_run(out) is not None:
            continue
        command = train_command(variant, args, out)
        if (out / "last.pt").is_file():
            command.append("--resume")
        print("$ " + shlex.join(command), flush=True)
        with open(args.out / f"{out.name}.log", "a") as log:
            code = subprocess.call(command, stdout=log, stderr=subprocess.STDOUT, cwd=REPO_ROOT)
        if code != 0:
            print(f"{variant}: training failed (exit {code}); see {args.out / (out.name + '.log')}", file=sys.stderr)
            return code

    print(f"\nTable III on real video: {args.steps} steps x {PAIRS_PER_STEP} pairs each, from {args.init_backbone}, "
          f"val success with the fast tracker preset")
    header = f"{'variant':<14} {'best val':>8} {'at step':>7} {'final val':>9} {'loss (last 50)':>14} {'wall s':>8}"
    print(header)
    print("-" * len(header))
    for variant in args.variants:
        run = read_run(args.out / variant)
        print(f"{variant:<14} {run['best_val']:>8.3f} {run['best_step']:>7} {run['final_val']:>9.3f} "
              f"{run['loss_last50']:>14.4f} {run['train_s']:>8.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
