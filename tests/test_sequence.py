import json

import numpy as np
import pytest

from siamevent.data.sequence import Dataset, Sequence, read_boxes, read_timestamps_us, write_boxes
from siamevent.errors import SequenceError
from siamevent.events import EventStream


def _stream(n=50, w=32, h=24):
    rng = np.random.default_rng(1)
    return EventStream.from_arrays(
        rng.integers(0, w, n), rng.integers(0, h, n), np.sort(rng.integers(0, 100_000, n)), rng.integers(0, 2, n), w, h
    )


def test_create_and_reload(tmp_path):
    gt = np.array([[1, 2, 5, 6], [np.nan] * 4, [2, 3, 5, 6]])
    seq = Sequence.create(tmp_path / "a", _stream(), gt, [0, 10_000, 20_000], {"source": "test"})
    assert seq.name == "a" and (seq.width, seq.height) == (32, 24)
    assert np.array_equal(np.isnan(seq.groundtruth), np.isnan(gt))
    assert np.allclose(seq.groundtruth[[0, 2]], gt[[0, 2]])
    assert seq.timestamps_us.tolist() == [0, 10_000, 20_000]
    assert len(seq.events()) == 50
    assert json.loads((tmp_path / "a" / "meta.json").read_text())["source"] == "test"
    with pytest.raises(SequenceError, match="already exists"):
        Sequence.create(tmp_path / "a", _stream(), gt, [0, 1, 2], {})
    ds = Dataset(tmp_path)
    assert ds.names == ["a"] and ds["a"].name == "a" and len(ds) == 1


def test_mismatched_rows_rejected(tmp_path):
    with pytest.raises(SequenceError, match="2 GT rows but 3 timestamps"):
        Sequence.create(tmp_path / "b", _stream(), np.ones((2, 4)), [0, 1, 2], {})
    seq_dir = tmp_path / "c"
    Sequence.create(seq_dir, _stream(), np.ones((2, 4)), [0, 1], {})
    (seq_dir / "timestamps.txt").write_text("0\n1\n2\n")
    with pytest.raises(SequenceError, match="must match one to one"):
        Sequence(seq_dir)


def test_box_and_timestamp_files(tmp_path):
    path = tmp_path / "gt.txt"
    path.write_text("1\t2\t3\t4\n5,6,7,8\n9 10 11 12\nnan,nan,nan,nan\n")
    boxes = read_boxes(path)
    assert boxes.shape == (4, 4) and np.isnan(boxes[3]).all()
    write_boxes(tmp_path / "out.txt", boxes)
    assert np.array_equal(read_boxes(tmp_path / "out.txt"), boxes, equal_nan=True)
    path.write_text("1,2,x,4\n")
    with pytest.raises(SequenceError, match=":1: non-numeric"):
        read_boxes(path)
    ts = tmp_path / "ts.txt"
    ts.write_text("0\n5\n3\n")
    with pytest.raises(SequenceError, match="must increase"):
        read_timestamps_us(ts)


def test_dataset_without_sequences(tmp_path):
    with pytest.raises(SequenceError, match="holds no sequence"):
        Dataset(tmp_path)
