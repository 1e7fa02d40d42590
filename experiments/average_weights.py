"""Average the weights of checkpoints that share a start ("model soup", uniform): one checkpoint out.

Floating-point tensors (weights and BatchNorm statistics) are averaged; integer ones (BatchNorm's
batch counter) come from the first checkpoint, as does the config.

    python experiments/average_weights.py --out $OUT/soup/A.pt runs/x/best.pt runs/x/last.pt
"""

from __future__ import annotations

import argparse

from siamevent.models.checkpoint import build_network
from siamevent.training.checkpoint import read_checkpoint, save_checkpoint


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+", help="checkpoints of one network configuration")
    parser.add_argument("--out", required=True, help="the averaged checkpoint to write")
    args = parser.parse_args()
    payloads = [read_checkpoint(path) for path in args.checkpoints]
    first = payloads[0]
    first["model"] = {
        name: sum(p["model"][name] for p in payloads) / len(payloads) if tensor.is_floating_point() else tensor
        for name, tensor in first["model"].items()
    }
    net = build_network(first, first["config"].model, args.out)
    print("wrote", save_checkpoint(args.out, net, first["config"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
