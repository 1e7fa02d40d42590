"""``siamevent train``: train SiamEventNet (or the SiamFC-on-frames baseline) from a preset or config file."""

from __future__ import annotations

import argparse

from siamevent.cli import add_device_option


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train the Siamese network on event (or frame) pairs",
        description="Train from a preset (fast, paper) or a saved .json/.yaml config. "
                    "Multi-GPU/CPU: torchrun --nproc_per_node N -m siamevent.cli train ...",
    )
    parser.add_argument("--config", help="preset name (fast, paper) or config path; "
                                          "default with --resume: OUT/config.json")
    parser.add_argument("--out", required=True, help="run directory (checkpoints, config.json, train_log.jsonl)")
    parser.add_argument("--data", help="dataset directory of sequence dirs (default: procedural scenes)")
    parser.add_argument("--split", metavar="NAME",
                        help="train only on split NAME of DATA/splits.json (e.g. train)")
    parser.add_argument("--val", metavar="DIR",
                        help="validation dataset: tracked every --val-every steps with the tracker the run "
                             "ships; its success score is logged and picks OUT/best.pt")
    parser.add_argument("--val-split", metavar="NAME", help="only split NAME of DIR/splits.json (e.g. val)")
    parser.add_argument("--val-every", type=int, metavar="N", help="validate every N steps (default 200)")
    parser.add_argument("--val-tracker-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the validation tracker's config, as track's --tracker-set "
                             "(repeatable)")
    parser.add_argument("--val-protocol", choices=("ope", "tre", "sre"),
                        help="one run per validation sequence (ope, the default), or the runs of OTB's temporal "
                             "(tre: from the start of each of --val-segments parts) or spatial (sre) robustness "
                             "evaluation, as evaluate's --protocol")
    parser.add_argument("--val-segments", type=int, metavar="N", help="TRE: parts per sequence (default 20)")
    parser.add_argument("--init-backbone", metavar="CHECKPOINT",
                        help="start from this checkpoint's backbone and head even if its input differs "
                             "(e.g. the SiamFC frames weights for an event network)")
    parser.add_argument("--init-weights", metavar="CHECKPOINT",
                        help="fine-tune: start from this checkpoint's weights (e.g. the shipped "
                             "siamevent/weights/fast/model.pt); the model configs must match")
    parser.add_argument("--resume", action="store_true", help="continue exactly from OUT/last.pt")
    parser.add_argument("--epochs", type=int, help="override train.epochs")
    parser.add_argument("--epoch-size", type=int, help="override train.epoch_size (pairs per epoch)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override any field, e.g. --set model.representation=count2 "
                             "--set train.pairs.edge_init=false (repeatable)")
    add_device_option(parser, "the network", default=None, default_help="train.device of the config (auto)")
    parser.add_argument("--amp", action="store_true",
                        help="CUDA: train in mixed precision (float16 autocast with loss scaling; train.amp)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=run, output_folders=("out",))


def build_config(args: argparse.Namespace):
    """The ExperimentConfig these arguments describe."""
    from pathlib import Path

    from siamevent.errors import ConfigError
    from siamevent.training.config import ExperimentConfig, load_experiment_config

    if args.config:
        config = load_experiment_config(args.config)
    elif args.resume:
        config = ExperimentConfig.load(Path(args.out) / "config.json")
    else:
        raise ConfigError("siamevent train needs --config fast|paper|PATH (or --resume with an existing --out)")
    overrides = [normalise_set_item(item) for item in args.set]
    if args.epochs is not None:
        overrides.append(f"train.epochs={args.epochs}")
    if args.epoch_size is not None:
        overrides.append(f"train.epoch_size={args.epoch_size}")
    if args.data:
        # before --set, so that settings which need a dataset (train.procedural_fraction) validate
        config = config.replace(train=config.train.replace(source="dataset", data_dir=str(args.data)))
    if overrides:
        config = config.with_overrides(overrides)
    changes = {}
    if args.init_weights:
        changes["init_weights"] = str(args.init_weights)
    if args.init_backbone:
        changes["init_backbone"] = str(args.init_backbone)
    if args.split:
        if not args.data and config.train.source != "dataset":
            raise ConfigError("--split NAME needs --data DIR (the dataset whose splits.json names the split)")
        changes["data_split"] = args.split
    if args.val:
        changes["val_dir"] = str(args.val)
    if args.val_split:
        if not (args.val or config.train.val_dir):
            raise ConfigError("--val-split NAME needs --val DIR")
        changes["val_split"] = args.val_split
    if args.val_every is not None:
        changes["val_every_steps"] = args.val_every
    if args.val_tracker_set:
        from siamevent.tracking.config import parse_tracker_overrides

        parse_tracker_overrides(args.val_tracker_set)  # a typo fails now, not at the first validation
        changes["val_tracker_set"] = tuple(args.val_tracker_set)
    if args.val_protocol:
        changes["val_protocol"] = args.val_protocol
    if args.val_segments is not None:
        changes["val_segments"] = args.val_segments
    if args.device is not None:
        changes["device"] = args.device
    if args.amp:
        changes["amp"] = True
    if changes:
        config = config.replace(train=config.train.replace(**changes))
    return config


def normalise_set_item(item: str) -> str:
    """``KEY=VALUE`` with VALUE rewritten so the config's YAML reader gets what the user meant.

    ``1e-5`` becomes ``1.0e-05`` (PyYAML reads "1e-5" as a string), and non-finite
    numbers or broken YAML fail here, naming the --set item.
    """
    from siamevent.config import override_as_yaml, parse_override_value

    key, sep, raw = item.partition("=")
    if not sep:
        return item  # the config's own check names the expected key=value form
    return f"{key}={override_as_yaml(parse_override_value(raw, '--set', item))}"


def check_train_device(train_config) -> None:
    """``--device cuda`` without a GPU, or ``--amp`` off CUDA, fails as one line before any set-up."""
    from siamevent.devices import choose_device
    from siamevent.errors import ConfigError

    device = choose_device(train_config.device)
    if train_config.amp and device.type != "cuda":
        raise ConfigError(f"--amp (train.amp) is mixed precision on CUDA, and this run trains on {device.type}; "
                          "drop --amp")


def check_model_builds(config) -> None:
    """Build the network once before training, so a setting torch cannot use fails as one line now."""
    from siamevent.errors import ConfigError, SiamEventError

    try:
        from siamevent.models import SiamEventNet

        SiamEventNet(config.model)
    except SiamEventError:
        raise
    except Exception as exc:  # noqa: BLE001 - torch's own errors (RuntimeError, ValueError) for impossible sizes
        reason = " ".join(str(exc).split())[:160]
        raise ConfigError(
            f"the model cannot be built from these settings ({type(exc).__name__}: {reason}); "
            "check the model.* values given by --config / --set"
        ) from None


def run(args: argparse.Namespace) -> int:
    import os
    from pathlib import Path

    from siamevent.io_utils import check_output_folder
    from siamevent.training.trainer import train

    config = build_config(args)
    check_train_device(config.train)
    check_model_builds(config)
    check_output_folder(args.out, "--out")
    summary = train(config, args.out, resume=args.resume, progress=False if args.no_progress else None)
    if int(os.environ.get("RANK", "0")) == 0:  # one summary line under torchrun
        print(f"trained {summary['steps']} steps ({summary['steps_per_s']:.3f} steps/s this run, "
              f"{summary['world_size']} process(es) on {summary['device']}); "
              f"final loss {summary['final_loss']:.4f}; model: {summary['model']}")
        if summary["best_val_step"] is not None:
            print(f"best validation success {summary['best_val_success']:.4f} at step "
                  f"{summary['best_val_step']}: {Path(args.out) / 'best.pt'}")
    return 0
