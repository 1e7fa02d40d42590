"""Widen a checkpoint's AlexNet-BN to twice its channels, computing the same responses (Net2WiderNet).

A wider `fast` network could not start from the frames network trained on the same videos: the
backbone start (`--init-backbone`) copies only tensors of matching shape, so a width-0.5 network
would start from random weights. This writes a width-2x copy of a checkpoint whose every channel
is one of the old channels, so the widened network gives the same responses at the start:

* each channel of conv1..conv5 appears twice, both copies in the old channel's group (conv2,
  conv4 and conv5 are two-group convolutions), with its filter, bias and BatchNorm copied;
* a layer's weights from the two copies of one input channel split the old weight between them,
  as r and 1 - r with r drawn in [0.25, 0.75] per weight, so their sum is the old weight but the
  copies get different gradients and can grow apart (equal halves would keep them equal forever);
* conv5's two copies of a channel are scaled by cos(a) and sin(a) (a near 45 degrees) through
  its BatchNorm, so that the cross-correlation, a sum over channels of products, is unchanged.

    python experiments/widen_network.py --out $OUT/cand/siamfc_166d1a3_w05.pt $OUT/cand/siamfc_166d1a3.pt
"""

from __future__ import annotations

import argparse
import math

import torch

from siamevent.errors import CheckpointError
from siamevent.models.checkpoint import build_network
from siamevent.training.checkpoint import read_checkpoint, save_checkpoint

LAYERS = ("conv1", "conv2", "conv3", "conv4", "conv5")


def copy_map(channels: int, groups: int) -> torch.Tensor:
    """For each of ``2 * channels`` new channels, the old channel it copies, group by group."""
    per_group = channels // groups
    new = torch.arange(2 * channels)
    group = new // (2 * per_group)
    return group * per_group + (new % (2 * per_group)) % per_group


def first_copies(sources: torch.Tensor) -> torch.Tensor:
    """True where a new channel is the first copy of its old channel."""
    seen: set[int] = set()
    flags = []
    for source in sources.tolist():
        flags.append(source not in seen)
        seen.add(source)
    return torch.tensor(flags)


def split_weights(weight: torch.Tensor, in_map: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """``weight`` (out, in / groups, k, k) with its inputs widened as ``in_map`` copied them: the
    two copies of an input channel share its weight as r and 1 - r."""
    in_per_group = weight.shape[1]
    # group 0's copies; copy_map lays out every group's alike
    local = in_map[: 2 * in_per_group]
    share = torch.empty(weight.shape).uniform_(0.25, 0.75, generator=generator)[:, local]
    first = first_copies(local)[None, :, None, None]
    return weight[:, local] * torch.where(first, share, 1 - share)


def widen_state(state: dict, groups: dict[str, int], seed: int) -> dict:
    generator = torch.Generator().manual_seed(seed)
    new = dict(state)
    in_map = None
    for index, layer in enumerate(LAYERS):
        conv, norm = f"backbone.{layer}.0", f"backbone.{layer}.1"
        weight = state[f"{conv}.weight"]
        # a layer's copies stay in its own groups and in those its successor reads them in
        following = groups[LAYERS[index + 1]] if index + 1 < len(LAYERS) else 1
        out_map = copy_map(weight.shape[0], max(groups[layer], following))
        if in_map is not None:
            weight = split_weights(weight, in_map, generator)
        new[f"{conv}.weight"] = weight[out_map].clone()
        new[f"{conv}.bias"] = state[f"{conv}.bias"][out_map].clone()
        for name in ("weight", "bias", "running_mean", "running_var"):
            new[f"{norm}.{name}"] = state[f"{norm}.{name}"][out_map].clone()
        in_map = out_map
    # conv5's copies through its BatchNorm's affine: cos^2 + sin^2 = 1 keeps every correlation
    old_channels = state["backbone.conv5.1.weight"].shape[0]
    angle = math.pi / 4 + torch.empty(old_channels).uniform_(-math.pi / 12, math.pi / 12, generator=generator)
    scale = torch.where(first_copies(in_map), torch.cos(angle[in_map]), torch.sin(angle[in_map]))
    for name in ("weight", "bias"):
        new[f"backbone.conv5.1.{name}"] = new[f"backbone.conv5.1.{name}"] * scale
    return new


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", help="a checkpoint of the AlexNet-BN Siamese network")
    parser.add_argument("--out", required=True, help="the widened checkpoint to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the weight shares")
    args = parser.parse_args()
    payload = read_checkpoint(args.checkpoint)
    config = payload["config"]
    narrow = build_network(payload, config.model, args.checkpoint)
    groups = {layer: getattr(narrow.backbone, layer)[0].groups for layer in LAYERS}
    wide_config = config.replace(model=config.model.replace(width_mult=2 * config.model.width_mult))
    payload["model"] = widen_state(payload["model"], groups, args.seed)
    try:
        wide = build_network(payload, wide_config.model, args.out)
    except CheckpointError as exc:  # a width whose rounded channel counts do not double, a second backbone
        raise SystemExit(f"widen_network: this network cannot be widened by copying: {exc}") from None
    check_same_responses(narrow, wide)
    print("wrote", save_checkpoint(args.out, wide, wide_config))
    return 0


def check_same_responses(narrow, wide) -> None:
    torch.manual_seed(0)
    channels = narrow.backbone.in_channels
    z = torch.rand(2, channels, 127, 127)
    x = torch.rand(2, channels, 255, 255)
    with torch.no_grad():
        before, after = narrow(z, x), wide(z, x)
    error = float((after - before).abs().max() / before.abs().max())
    print(f"response of the widened network: largest difference {error:.2e} of the largest response")
    if error > 1e-4:
        raise SystemExit(f"widen_network: the widened network's responses differ ({error:.2e}); not written")


if __name__ == "__main__":
    raise SystemExit(main())
