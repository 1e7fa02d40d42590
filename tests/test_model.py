"""SiamEventNet: layer structure, response sizes, correlation and the event path."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from siamevent.crops import crop_region_events
from siamevent.errors import ConfigError
from siamevent.events import EventStream
from siamevent.models import AlexNetBN, ModelConfig, SiamEventNet, XCorrHead, cross_correlate
from siamevent.training.config import feature_size, preset


def test_alexnet_has_batchnorm_after_every_conv_including_conv5():
    net = AlexNetBN(18)
    layers = [m for m in net.modules() if isinstance(m, (nn.Conv2d, nn.BatchNorm2d))]
    kinds = [type(m).__name__ for m in layers]
    assert kinds == ["Conv2d", "BatchNorm2d"] * 5
    convs = [m for m in layers if isinstance(m, nn.Conv2d)]
    assert convs[0].in_channels == 18 and convs[0].kernel_size == (11, 11) and convs[0].stride == (2, 2)
    assert [c.out_channels for c in convs] == [96, 256, 384, 384, 256]
    assert convs[1].groups == 2 and convs[1].kernel_size == (5, 5)
    assert not any(isinstance(m, nn.Linear) for m in net.modules())
    assert not isinstance(list(net.conv5)[-1], nn.ReLU)


def test_paper_crops_give_17x17_response_with_stride_8():
    net = SiamEventNet(ModelConfig(representation="frames")).eval()
    with torch.no_grad():
        zf = net.features(torch.randn(2, 3, 127, 127))
        xf = net.features(torch.randn(2, 3, 255, 255))
        response = net.correlate(zf, xf)
    assert zf.shape == (2, 256, 6, 6) and xf.shape == (2, 256, 22, 22)
    assert response.shape == (2, 1, 17, 17)
    assert ModelConfig().response_size == 17 and ModelConfig().total_stride == 8
    assert feature_size(127 + 8) == feature_size(127) + 1


def test_fast_preset_sizes():
    config = preset("fast").model
    net = SiamEventNet(config.replace(representation="frames", input_norm="none")).eval()
    with torch.no_grad():
        out = net(torch.randn(1, 3, config.exemplar_size, config.exemplar_size),
                  torch.randn(3, 3, config.instance_size, config.instance_size))
    assert out.shape == (3, 1, config.response_size, config.response_size) == (3, 1, 15, 15)


def test_cross_correlate_equals_a_per_sample_loop_and_broadcasts_one_template():
    torch.manual_seed(0)
    zf, xf = torch.randn(3, 4, 2, 2), torch.randn(3, 4, 5, 5)
    loop = torch.stack([torch.nn.functional.conv2d(xf[i:i + 1], zf[i:i + 1])[0] for i in range(3)])
    torch.testing.assert_close(cross_correlate(zf, xf), loop)
    shared = cross_correlate(zf[:1], xf)
    torch.testing.assert_close(shared, torch.nn.functional.conv2d(xf, zf[:1]))
    with pytest.raises(ValueError, match="batch"):
        cross_correlate(zf[:2], xf)


def test_head_learnable_scale_and_bias_versus_fixed():
    learnable, fixed = XCorrHead(0.001, learnable=True), XCorrHead(0.001, learnable=False)
    assert {n for n, _ in learnable.named_parameters()} == {"log_gain", "bias"}
    assert not list(fixed.parameters()) and set(dict(fixed.named_buffers())) == {"out_scale", "log_gain", "bias"}
    zf, xf = torch.randn(2, 4, 2, 2), torch.randn(2, 4, 5, 5)
    torch.testing.assert_close(learnable(zf, xf), fixed(zf, xf))
    torch.testing.assert_close(fixed(zf, xf), 0.001 * cross_correlate(zf, xf))


@pytest.mark.parametrize("name,channels", [("est", 18), ("count1", 1), ("count2", 2), ("voxel2", 2)])
def test_event_models_take_representation_channels(name, channels):
    net = SiamEventNet(ModelConfig(representation=name))
    assert net.uses_events and net.in_channels == channels
    assert net.backbone.conv1[0].in_channels == channels


def test_event_path_is_differentiable_end_to_end():
    torch.manual_seed(0)
    config = ModelConfig(representation="est", bins=3, exemplar_size=95, instance_size=111, width_mult=0.25)
    net = SiamEventNet(config)
    n = 500
    g = torch.Generator().manual_seed(1)
    stream = EventStream.from_arrays(torch.randint(0, 60, (n,), generator=g).numpy(),
                                     torch.randint(0, 50, (n,), generator=g).numpy(),
                                     torch.sort(torch.randint(0, 1000, (n,), generator=g)).values.numpy(),
                                     torch.randint(0, 2, (n,), generator=g).numpy(), 60, 50)
    z = net.embed_crops([crop_region_events(stream, 30, 25, 20, 20, 95)], 95, [(0, 1000)])
    x = net.embed_crops([crop_region_events(stream, 30, 25, 30, 30, 111)], 111, [(0, 1000)])
    assert z.shape == (1, 6, 95, 95) and x.shape == (1, 6, 111, 111)
    response = net(z, x)
    assert response.shape == (1, 1, config.response_size, config.response_size)
    response.sum().backward()
    assert all(p.grad is not None for p in net.representation.parameters())


def test_frames_model_has_no_embedding():
    net = SiamEventNet(ModelConfig(representation="frames"))
    assert net.representation is None and not net.uses_events
    with pytest.raises(ValueError, match="frames"):
        net.embed([torch.zeros(0, 4)], 10, 10)
    with pytest.raises(ValueError, match=r"\(B, 3, S, S\)"):
        net.features(torch.zeros(1, 18, 127, 127))


@pytest.mark.parametrize("changes,match", [
    ({"exemplar_size": 128}, "8k\\+7"),
    ({"exemplar_size": 79}, "8k\\+7"),
    ({"instance_size": 127}, "must exceed"),
    ({"representation": "rgb"}, "not one of"),
    ({"width_mult": 0}, "width_mult"),
])
def test_model_config_rejects_impossible_values(changes, match):
    with pytest.raises(ConfigError, match=match):
        ModelConfig.from_dict(changes)
