"""The region floor (``ModelConfig.min_region_frac``): its geometry, the training pairs cut with
it, the scale head's label under it, and the tracker's crops and size update with it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from siamevent import geometry
from siamevent.errors import ConfigError
from siamevent.models import SiamEventNet
from siamevent.tracking.config import tracker_preset
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from siamevent.training.pairs import PairSampler
from test_tracker import HEIGHT, SMALL_MODEL, WIDTH, moving_square
from test_training import ROW_US, tiny_config, write_split
from test_training import WIDTH as SEQUENCE_WIDTH


@pytest.fixture(scope="module")
def split_dir(tmp_path_factory):
    return write_split(tmp_path_factory.mktemp("region_floor_split"), seeds=(40, 41), num_train=1)


def test_a_region_floor_enlarges_only_regions_below_it_and_keeps_their_aspect():
    rw, rh = geometry.target_region_size(8.0, 16.0)  # 20 x 28: geometric-mean side 23.7
    fw, fh = geometry.target_region_size(8.0, 16.0, min_side=32.0)
    assert fw * fh == pytest.approx(32.0 ** 2) and fw / fh == pytest.approx(rw / rh)
    assert geometry.region_floor_log(8.0, 16.0, 32.0) == pytest.approx(math.log(32.0 / math.sqrt(rw * rh)))
    assert geometry.target_region_size(40.0, 20.0, min_side=32.0) == geometry.target_region_size(40.0, 20.0)
    assert geometry.region_floor_log(40.0, 20.0, 32.0) == 0.0
    sw, sh = geometry.search_region_size(8.0, 16.0, min_side=32.0)
    assert (sw, sh) == pytest.approx((fw * 255 / 127, fh * 255 / 127))
    with pytest.raises(ConfigError, match="min_region_frac"):
        SMALL_MODEL.replace(min_region_frac=1.5)


def _crop_scale_log(pair) -> float:
    """log of the search crop's pixels per sensor pixel over the template crop's (widths)."""
    return math.log(pair.template.region[2] / pair.search.region[2])


def test_floored_pairs_cut_floored_regions_and_label_the_size_change_their_crops_show(split_dir):
    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 1,
             "max_stretch": 0.0, "max_shift_px": 0.0, "size_jitter": 0.25}
    config = tiny_config(split_dir, data_split="train", pairs=pairs)
    floored_config = config.replace(model=config.model.replace(min_region_frac=0.5))
    plain, floored = PairSampler(config), PairSampler(floored_config)
    side = 0.5 * SEQUENCE_WIDTH  # 48 px: the test sequences' 18 x 14 px boxes have regions of 32 px
    factor = config.model.instance_size / config.model.exemplar_size
    for index in range(6):
        a, b = plain.pair(0, index), floored.pair(0, index)
        assert (a.sequence, a.search_window, a.template_window) == (b.sequence, b.search_window, b.template_window)
        assert math.sqrt(b.template.region[2] * b.template.region[3]) == pytest.approx(side)
        assert math.sqrt(b.search.region[2] * b.search.region[3]) == pytest.approx(side * factor)
        # The head reads the target's size in the search crop against the template crop's: the
        # floored label moves by exactly what the floor changed between the two crops' scales.
        moved = np.subtract(b.size_log_change, a.size_log_change)
        np.testing.assert_allclose(moved, [_crop_scale_log(b) - _crop_scale_log(a)] * 2, atol=1e-9)
    assert floored.pair(0, 0).size_log_change != plain.pair(0, 0).size_log_change


def test_the_tracker_crops_floored_regions_and_reads_the_head_against_the_templates_floor():
    model = SMALL_MODEL.replace(scale_head=True, min_region_frac=0.5)  # a 64 px side on the 128 px sensor
    torch.manual_seed(0)
    net = SiamEventNet(model).eval()  # a new head predicts no change: the crops show the template's size
    stream, boxes, ts = moving_square(num_steps=2)
    config = tracker_preset("fast", edge_detector=False, max_search_density=0.0, scale_head_lr=0.5)
    tracker = SiamEventTracker(net, model, config)
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))  # 20 x 20: region 40 px
    side = 0.5 * max(WIDTH, HEIGHT)
    assert math.sqrt(math.prod(tracker._target_region(*tracker._size))) == pytest.approx(side)
    assert tracker._search_region() == pytest.approx((side * 127 / 87, side * 127 / 87))
    x, y = boxes[0][:2]
    tracker.place((x + 5, y + 5, 10.0, 10.0), int(ts[0]))  # told 10 x 10 px: the region floor is twice the template's
    _, _, w, h = tracker.update(tracker.window(stream, int(ts[0]), int(ts[1])), int(ts[1]))
    # Both crops are 64 px wide, so a head that sees no change means the template's 20 px: the
    # estimate moves halfway (scale_head_lr 0.5, in log) from 10 px to 20 px.
    assert (w, h) == pytest.approx((10.0 * math.sqrt(2.0), 10.0 * math.sqrt(2.0)))
    paper = SiamEventTracker(net, model.replace(min_region_frac=0.0), config)
    paper.init(paper.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    assert paper._search_region() == geometry.search_region_size(20.0, 20.0, 87, 127)
    paper.place((x + 5, y + 5, 10.0, 10.0), int(ts[0]))
    assert paper.update(paper.window(stream, int(ts[0]), int(ts[1])), int(ts[1]))[2:] == pytest.approx((10.0, 10.0))


def test_a_frames_network_takes_the_floor_from_the_frames_size(split_dir):
    frames = tiny_config(split_dir, data_split="train")
    frames = frames.replace(model=frames.model.replace(representation="frames", input_norm="none"))
    plain = PairSampler(frames).pair(0, 0)
    floored = PairSampler(frames.replace(model=frames.model.replace(min_region_frac=0.5))).pair(0, 0)
    bright = [int(np.count_nonzero(pair.template.max(axis=0) > 100)) for pair in (plain, floored)]
    # the 18 x 14 px square fills less of a template crop cut 48 px wide than of one cut 32 px wide
    assert 0 < bright[1] < 0.7 * bright[0]


def test_the_siamfc_frames_baseline_cuts_the_regions_its_weights_were_trained_with():
    from siamevent.baselines.siamfc_frames import SiamFCFrameTracker

    torch.manual_seed(0)
    net = SiamEventNet(SMALL_MODEL.replace(representation="frames", input_norm="none", min_region_frac=0.5))
    tracker = SiamFCFrameTracker(net=net, config="fast")
    searched = []
    locate = tracker.locator.locate
    tracker.locator.locate = lambda search, center, size, search_size, **kw: (
        searched.append(search_size) or locate(search, center, size, search_size, **kw))
    image = np.zeros((120, 160, 3), np.uint8)
    image[40:60, 50:70] = 255
    tracker.init_frame(image, (50, 40, 20, 20))  # region 40 px, under the 80 px floor
    tracker.update_frame(image)
    assert searched == [pytest.approx((80 * 127 / 87, 80 * 127 / 87))]
