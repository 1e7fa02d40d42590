"""The ONNX export of the two branches and the onnxruntime backend agree with torch."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch

from siamevent.errors import CheckpointError, TrackingError
from siamevent.models import SiamEventNet
from siamevent.tracking.config import tracker_preset
from siamevent.tracking.onnx_backend import OnnxBranches, export_onnx
from siamevent.tracking.siamese_core import TorchBranches
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from test_tracker import SMALL_MODEL, moving_square


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return SiamEventNet(SMALL_MODEL).eval()


def test_export_writes_two_separate_graphs(tmp_path, net):
    paths = export_onnx(net, SMALL_MODEL, tmp_path / "onnx")
    assert sorted(p.name for p in (tmp_path / "onnx").iterdir()) == [
        "model_config.json", "search.onnx", "template.onnx"]
    template = onnx.load(str(paths["template"]))
    search = onnx.load(str(paths["search"]))
    onnx.checker.check_model(template)
    onnx.checker.check_model(search)
    assert [i.name for i in template.graph.input] == ["z"]
    # The template features are an input of the search graph, not a baked-in constant.
    assert [i.name for i in search.graph.input] == ["x", "zf"]


def test_onnxruntime_responses_match_torch(tmp_path, net):
    export_onnx(net, SMALL_MODEL, tmp_path)
    onnx_branches = OnnxBranches.from_dir(tmp_path)
    torch_branches = TorchBranches(net)
    rng = np.random.default_rng(0)
    z = rng.random((1, 2, 87, 87), dtype=np.float32)
    for scales in (1, 3):
        x = rng.random((scales, 2, 127, 127), dtype=np.float32)
        expected = torch_branches.responses(torch_branches.template(z), x)
        got = onnx_branches.responses(onnx_branches.template(z), x)
        assert got.shape == expected.shape == (scales, 6, 6)
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5)
        # the search features the online filter learns from
        _, _, expected_features = torch_branches.responses_scales_and_features(torch_branches.template(z), x, False)
        _, _, features = onnx_branches.responses_scales_and_features(onnx_branches.template(z), x, False)
        assert features.shape == expected_features.shape and features.shape[0] == scales
        np.testing.assert_allclose(features, expected_features, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("online_filter_weight", [0.0, 0.5])
def test_onnx_backend_tracks_like_torch(net, online_filter_weight):
    stream, boxes, ts = moving_square(num_steps=8)
    config = tracker_preset("paper", edge_detector=False, online_filter_weight=online_filter_weight)
    torch_boxes = [r[1] for r in SiamEventTracker(net, SMALL_MODEL, config).track(stream, boxes[0], ts)]
    onnx_tracker = SiamEventTracker(net, SMALL_MODEL, config.replace(backend="onnx"))
    assert isinstance(onnx_tracker.locator.branches, OnnxBranches)
    onnx_boxes = [r[1] for r in onnx_tracker.track(stream, boxes[0], ts)]
    np.testing.assert_allclose(onnx_boxes, torch_boxes, atol=0.05)


def test_an_export_without_search_features_tracks_but_refuses_the_online_filter(tmp_path, net):
    paths = export_onnx(net, SMALL_MODEL, tmp_path)
    search = onnx.load(str(paths["search"]))
    assert [o.name for o in search.graph.output] == ["response", "features"]
    del search.graph.output[1]  # as graphs exported before the output existed
    onnx.save(search, str(paths["search"]))
    old = OnnxBranches.from_dir(tmp_path)
    assert not old.has_features
    stream, boxes, ts = moving_square(num_steps=4)
    plain = SiamEventTracker(net, SMALL_MODEL, tracker_preset("paper", edge_detector=False), branches=old)
    assert len(list(plain.track(stream, boxes[0], ts))) == len(ts)
    filtered = SiamEventTracker(net, SMALL_MODEL, tracker_preset("paper", edge_detector=False,
                                                                 online_filter_weight=0.5), branches=old)
    with pytest.raises(TrackingError, match="no 'features' output.*export-onnx"):
        list(filtered.track(stream, boxes[0], ts))


def test_missing_graph_is_a_checkpoint_error(tmp_path):
    with pytest.raises(CheckpointError, match="template.onnx.*export-onnx"):
        OnnxBranches.from_dir(tmp_path)
