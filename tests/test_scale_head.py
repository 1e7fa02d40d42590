"""The scale head: its correlation, the mis-sized training pairs, training it alone on a
finished network, and the tracker's size update from it (torch and onnxruntime alike)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from siamevent.errors import ConfigError
from siamevent.geometry import search_region_size
from siamevent.models import SiamEventNet
from siamevent.models.head import cross_correlate
from siamevent.models.scale_head import MAX_LOG_CHANGE, depthwise_correlate
from siamevent.tracking.config import tracker_preset
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from siamevent.training.checkpoint import load_model, save_checkpoint
from siamevent.training.pairs import PairSampler, collate_pairs
from test_tracker import SMALL_MODEL, moving_square
from test_training import ROW_US, tiny_config, write_split

HEAD_MODEL = SMALL_MODEL.replace(scale_head=True)


@pytest.fixture(scope="module")
def split_dir(tmp_path_factory):
    return write_split(tmp_path_factory.mktemp("scale_head_split"), seeds=(30, 31), num_train=1)


def test_depthwise_correlation_sums_to_the_response_and_shares_one_template():
    rng = torch.Generator().manual_seed(0)
    zf, xf = torch.randn(3, 8, 4, 4, generator=rng), torch.randn(3, 8, 10, 10, generator=rng)
    per_channel = depthwise_correlate(zf, xf)
    assert per_channel.shape == (3, 8, 7, 7)
    torch.testing.assert_close(per_channel.sum(dim=1, keepdim=True), cross_correlate(zf, xf), rtol=1e-4, atol=1e-4)
    shared = depthwise_correlate(zf[:1], xf)  # the tracker's scales: one template, several crops
    torch.testing.assert_close(shared, depthwise_correlate(zf[:1].expand(3, -1, -1, -1).contiguous(), xf))


@torch.no_grad()
def test_a_new_scale_head_predicts_no_change_and_stays_inside_its_range():
    net = SiamEventNet(HEAD_MODEL).eval()
    zf, xf = net.features(torch.rand(1, 2, 87, 87)), net.features(torch.rand(2, 2, 127, 127))
    maps = net.scale_maps(zf, xf)
    assert maps.shape == (2, 2, 6, 6) and torch.count_nonzero(maps) == 0
    net.scale_head.body[-1].bias.data.fill_(100.0)
    assert float(net.scale_maps(zf, xf).max()) == pytest.approx(MAX_LOG_CHANGE)
    with pytest.raises(ValueError, match="no scale head"):
        SiamEventNet(SMALL_MODEL).scale_maps(zf, xf)


def test_size_jitter_cuts_the_search_for_a_wrong_size_and_records_the_change_that_undoes_it(split_dir):
    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 1,
             "max_stretch": 0.0, "max_shift_px": 0.0}
    config = tiny_config(split_dir, data_split="train", pairs=pairs)
    plain = PairSampler(config)
    jittered = PairSampler(tiny_config(split_dir, data_split="train", pairs={**pairs, "size_jitter": 0.4}))
    changes = []
    for index in range(8):
        a, b = plain.pair(0, index), jittered.pair(0, index)
        assert a.size_log_change == (0.0, 0.0)
        assert (a.sequence, a.search_window) == (b.sequence, b.search_window)  # the same draw otherwise
        lw, lh = b.size_log_change
        assert abs(lw) <= 0.4 * 4 / 3 and abs(lh) <= 0.4 * 4 / 3
        # a's region was cut for the true box; b's for the box that exp(change) turns into the true one
        cx, cy, rw, rh = a.search.region
        true_w, true_h = _box_size_from_region(rw, rh, config)
        expected = search_region_size(true_w / math.exp(lw), true_h / math.exp(lh),
                                      config.model.exemplar_size, config.model.instance_size)
        np.testing.assert_allclose(b.search.region[2:], expected, rtol=1e-6)
        np.testing.assert_allclose(b.search.region[:2], (cx, cy), atol=1e-9)  # same centre
        changes.append((lw, lh))
    assert np.ptp(np.asarray(changes)) > 0.1
    batch = collate_pairs([jittered.pair(0, 0), jittered.pair(0, 1)])
    assert batch["size_log_changes"].shape == (2, 2)
    with pytest.raises(ConfigError, match="size_jitter"):
        tiny_config(split_dir, pairs={**pairs, "size_jitter": 0.6})


def _box_size_from_region(rw: float, rh: float, config) -> tuple[float, float]:
    """Invert ``search_region_size``: the region is (w + p) x (h + p) scaled, p = (w + h) / 2."""
    factor = config.model.instance_size / config.model.exemplar_size
    tw, th = rw / factor, rh / factor  # w + p, h + p
    # w + (w + h) / 2 = tw and h + (w + h) / 2 = th  ->  w = (3 tw - th) / 4, h = (3 th - tw) / 4
    return (3 * tw - th) / 4, (3 * th - tw) / 4


def test_the_scale_head_trains_alone_on_a_frozen_network(split_dir, tmp_path):
    from siamevent.training.trainer import train

    start_config = tiny_config(split_dir, data_split="train")
    start = SiamEventNet(start_config.model)
    save_checkpoint(tmp_path / "start.pt", start, start_config)
    pairs = {"edge_init": False, "max_gap_us": 60_000, "min_events": 5, "size_jitter": 0.4}
    config = tiny_config(split_dir, epochs=1, epoch_size=8, data_split="train", pairs=pairs,
                         init_backbone=str(tmp_path / "start.pt"), frozen_layers=("backbone", "head"),
                         frozen_statistics=True, lr_initial=0.05, lr_final=0.05)
    config = config.replace(model=config.model.replace(scale_head=True))
    train(config, tmp_path / "run", progress=False)
    net, _ = load_model(tmp_path / "run" / "model.pt")
    learned, before = net.state_dict(), start.state_dict()
    for name, tensor in before.items():  # weights and BatchNorm statistics alike
        assert torch.equal(learned[name], tensor), name
    assert any(not torch.equal(tensor, SiamEventNet(config.model).state_dict()[name])
               for name, tensor in learned.items() if name.startswith("scale_head.") and "num_batches" not in name)
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert all(record["scale"] >= 0 for record in log)
    with pytest.raises(ConfigError, match="frozen_statistics"):
        tiny_config(split_dir, frozen_statistics=True)


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_the_tracker_moves_the_size_by_the_heads_change_at_the_peak(backend):
    torch.manual_seed(0)
    net = SiamEventNet(HEAD_MODEL).eval()
    net.scale_head.body[-1].bias.data = torch.tensor([0.3, -0.2])  # every cell: wider, shorter
    stream, boxes, ts = moving_square(num_steps=3)
    config = tracker_preset("fast", edge_detector=False, backend=backend, max_search_density=0.0, scale_head_lr=0.0)
    sizes = [r[1][2:] for r in SiamEventTracker(net, HEAD_MODEL, config.replace(scale_head_lr=0.5))
             .track(stream, boxes[0], ts)]
    expected = np.asarray(boxes[0][2:]) * np.exp(0.5 * np.tanh([0.3, -0.2]) * MAX_LOG_CHANGE)
    np.testing.assert_allclose(sizes[1], expected, rtol=1e-4)
    unused = [r[1][2:] for r in SiamEventTracker(net, HEAD_MODEL, config).track(stream, boxes[0], ts)]
    np.testing.assert_allclose(unused, [boxes[0][2:]] * len(unused))  # scale_head_lr 0: one size
    plain = SiamEventNet(SMALL_MODEL).eval()  # a network without the head ignores scale_head_lr
    ignored = [r[1][2:] for r in SiamEventTracker(plain, SMALL_MODEL, config.replace(scale_head_lr=0.5))
               .track(stream, boxes[0], ts)]
    np.testing.assert_allclose(ignored, [boxes[0][2:]] * len(ignored))
    with pytest.raises(ConfigError, match="scale_head_lr"):
        tracker_preset("fast", scale_head_lr=1.5)
