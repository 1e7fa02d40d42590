"""``--shard K/N``: shards of a benchmark, run apart (a job array), merge into the one-shot run's results."""

from __future__ import annotations

import json

import pytest

from siamevent.cli import main
from siamevent.errors import ConfigError
from siamevent.shards import Shard
from test_evaluate_cli import make_dataset

REPLAY = "outside_trackers:Replay"


def test_shards_cover_every_name_once_in_a_fixed_order():
    names = [f"seq{k:02d}" for k in range(11)][::-1]
    parts = [Shard(k, 4).select(names) for k in range(4)]
    assert sorted(sum(parts, [])) == sorted(names)
    assert parts[1] == ["seq01", "seq05", "seq09"]
    assert Shard.parse("3/8") == Shard(3, 8) and Shard(3, 8).label == "3-of-8"
    for bad in ("8/8", "-1/8", "1/0", "a/b", "3"):
        with pytest.raises(ConfigError, match="--shard"):
            Shard.parse(bad)


def evaluate(dataset, out, *extra):
    return main(["evaluate", "--dataset", str(dataset), "--trackers", f"{REPLAY},kcf", "--out", str(out),
                 "--workers", "1", *extra])


def test_sharded_runs_into_one_out_merge_into_the_results_of_a_one_shot_run(tmp_path):
    dataset = make_dataset(tmp_path / "data", names=("alpha", "beta", "gamma"))
    one_shot, sharded = tmp_path / "one_shot", tmp_path / "sharded"
    assert evaluate(dataset, one_shot) == 0
    for k in range(2):
        assert evaluate(dataset, sharded, "--shard", f"{k}/2") == 0
    first = json.loads((sharded / "shards" / "0-of-2" / "results.json").read_text())
    assert first["sequences"] == ["alpha", "gamma"] and first["shard"] == "0-of-2"
    assert not (sharded / "results.json").exists()
    assert evaluate(dataset, sharded) == 0  # the merge: every result reused, none tracked again
    merged = json.loads((sharded / "results.json").read_text())
    expected = json.loads((one_shot / "results.json").read_text())
    assert merged.pop("resumed_results") == 6 and expected.pop("resumed_results") == 0
    # kcf's times are measured, so they are the shards'; the Replay tracker's are fixed, so all of it matches
    for result in (merged, expected):
        for scores in [result["trackers"]["kcf"]["overall"], *result["trackers"]["kcf"]["sequences"].values()]:
            scores.pop("fps")
    assert merged == expected


def test_a_shard_refuses_overwrite_and_export_and_an_empty_shard_has_nothing_to_do(tmp_path, capsys):
    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    assert evaluate(dataset, tmp_path / "out", "--shard", "0/2", "--overwrite") == 1
    assert "would delete the other shards' results" in capsys.readouterr().err
    assert evaluate(dataset, tmp_path / "out", "--shard", "0/2", "--export", "got10k") == 1
    assert "export in the merge" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="no sequence falls in this shard"):
        assert evaluate(dataset, tmp_path / "out", "--shard", "1/2") == 0  # an array task with no work succeeds
    assert not (tmp_path / "out" / "shards").exists()


def test_simulate_shards_a_folder_of_videos(tmp_path, capsys):
    from siamevent.data.sequence import Dataset
    from test_simulate_folder import _write_video

    videos = tmp_path / "videos"
    for name, speed in (("alpha", 3), ("beta", 5), ("gamma", 2)):
        _write_video(videos, name, speed)
    out = tmp_path / "out"
    assert main(["simulate", str(videos), "--out", str(out), "--shard", "1/2", "--no-blur"]) == 0
    assert Dataset(out).names == ["beta"]
    assert main(["simulate", str(videos), "--out", str(out), "--shard", "0/2", "--no-blur"]) == 0
    assert Dataset(out).names == ["alpha", "beta", "gamma"]
    assert main(["simulate", str(videos / "alpha"), "--out", str(tmp_path / "one"), "--shard", "0/2"]) == 1
    assert "--shard splits a folder of videos" in capsys.readouterr().err
