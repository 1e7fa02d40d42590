import dataclasses
import json

import numpy as np
import pytest

from siamevent import geometry
from siamevent.config import StrictConfig
from siamevent.errors import ConfigError, TrackingError


@dataclasses.dataclass(frozen=True)
class Inner(StrictConfig):
    rate: float = 1.0


@dataclasses.dataclass(frozen=True)
class Outer(StrictConfig):
    name: str = "x"
    steps: int = 3
    sizes: tuple[int, ...] = (1, 2)
    inner: Inner = Inner()
    flag: bool = False


def test_unknown_key_rejected_with_names():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['stpes'\]"):
        Outer.from_dict({"stpes": 4})
    with pytest.raises(ConfigError, match=r"Outer.inner: unknown key\(s\) \['rat'\]"):
        Outer.from_dict({"inner": {"rat": 2}})


def test_types_checked():
    with pytest.raises(ConfigError, match="expected an integer"):
        Outer.from_dict({"steps": "four"})
    with pytest.raises(ConfigError, match="true/false"):
        Outer.from_dict({"flag": 1})


def test_roundtrip_json_yaml(tmp_path):
    cfg = Outer.from_dict({"steps": 7, "sizes": [3, 4, 5], "inner": {"rate": 2}})
    assert cfg.inner.rate == 2.0 and cfg.sizes == (3, 4, 5)
    for name in ("c.json", "c.yaml"):
        cfg.save(tmp_path / name)
        assert Outer.load(tmp_path / name) == cfg
    assert json.loads((tmp_path / "c.json").read_text())["steps"] == 7
    assert cfg.replace(steps=1).steps == 1


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Outer().steps = 1


def test_target_region_matches_paper_formula():
    w, h = 40.0, 20.0
    rw, rh = geometry.target_region_size(w, h)
    assert (rw, rh) == (0.5 * h + 1.5 * w, 0.5 * w + 1.5 * h)
    sw, sh = geometry.search_region_size(w, h)
    assert sw == pytest.approx(rw * 255 / 127) and sh == pytest.approx(rh * 255 / 127)


def test_clamp_box_inside_sensor():
    assert geometry.clamp_box((-10, -10, 20, 20), 100, 80) == (0.0, 0.0, 20.0, 20.0)
    assert geometry.clamp_box((90, 70, 20, 20), 100, 80) == (80.0, 60.0, 20.0, 20.0)
    x, y, w, h = geometry.clamp_box((0, 0, 500, 500), 100, 80)
    assert (w, h) == (100.0, 80.0) and (x, y) == (0.0, 0.0)
    assert geometry.clamp_box((10, 10, 0.1, 0.1), 100, 80)[2:] == (1.0, 1.0)


def test_check_box_rejects_nan_and_nonpositive():
    with pytest.raises(TrackingError, match="non-finite"):
        geometry.check_box((0, np.nan, 1, 1))
    with pytest.raises(TrackingError, match="positive width"):
        geometry.check_box((0, 0, 0, 1))
    with pytest.raises(TrackingError, match="four numbers"):
        geometry.check_box((0, 0, 1))


def test_cosine_window_and_scales():
    win = geometry.cosine_window(17)
    assert win.shape == (17, 17) and win.sum() == pytest.approx(1.0)
    assert np.unravel_index(win.argmax(), win.shape) == (8, 8)
    scales = geometry.scale_factors(3, 1.0375)
    assert scales == pytest.approx([1 / 1.0375, 1.0, 1.0375])
