"""Run trackers over a dataset of sequence directories and score them (got10k ``ExperimentOTB`` style).

Outputs under ``out_dir``::

    <tracker>/<sequence>.txt          x,y,w,h per GT row (got10k result file)
    <tracker>/<sequence>_time.txt     seconds of compute per GT row
    streaming/<tracker>/<sequence>.txt   with ``streaming=True``: the boxes available at each GT time
    results.json, results.md, success_plot.png, precision_plot.png

Sequences run in parallel in worker processes (spawn context, one torch/OpenCV
thread each, so two workers on two cores do not oversubscribe). A tracker that
cannot be built (e.g. missing weights) or fails on a sequence is reported by one
line and left out of the scores; the other trackers still run.
"""

from __future__ import annotations

import json
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Dataset, Sequence, write_boxes
from siamevent.errors import SiamEventError
from siamevent.evaluation.metrics import Curves, mean_curves, sequence_curves
from siamevent.evaluation.registry import make_tracker
from siamevent.evaluation.streaming import StreamingOptions, stream_track
from siamevent.io_utils import atomic_write_text
from siamevent.threads import one_thread, use_one_thread


@dataclass(frozen=True)
class Task:
    tracker: str
    options: dict
    sequence_dir: str
    streaming: StreamingOptions | None


@dataclass
class TaskOutcome:
    tracker: str
    sequence: str
    boxes: np.ndarray | None = None
    compute_s: np.ndarray | None = None
    streaming_boxes: np.ndarray | None = None
    streaming_updates: int = 0
    error: str | None = None


@dataclass
class TrackerScores:
    """Offline (and optionally streaming) curves of one tracker: overall and per sequence."""

    sequences: dict[str, Curves] = field(default_factory=dict)
    fps: dict[str, float] = field(default_factory=dict)
    streaming: dict[str, Curves] = field(default_factory=dict)

    @property
    def overall(self) -> Curves:
        return mean_curves(list(self.sequences.values()))

    @property
    def overall_streaming(self) -> Curves | None:
        return mean_curves(list(self.streaming.values())) if self.streaming else None


@dataclass
class ExperimentResult:
    out_dir: Path
    trackers: dict[str, TrackerScores]
    failures: dict[str, str]
    skip_first: bool
    total_fps: dict[str, float]

    def to_dict(self) -> dict:
        out = {"skip_first": self.skip_first, "trackers": {}, "failures": self.failures}
        for name, scores in self.trackers.items():
            entry = {
                "overall": {**scores.overall.scores().to_dict(), "fps": self.total_fps[name]},
                "sequences": {
                    seq: {**curves.scores().to_dict(), "fps": scores.fps[seq]}
                    for seq, curves in scores.sequences.items()
                },
            }
            if scores.streaming:
                entry["streaming"] = {
                    "overall": scores.overall_streaming.scores().to_dict(),
                    "sequences": {seq: c.scores().to_dict() for seq, c in scores.streaming.items()},
                }
            out["trackers"][name] = entry
        return out


def run_task(task: Task) -> TaskOutcome:
    """Build the tracker fresh, track one sequence (offline, then streaming), never raise."""
    sequence_name = Path(task.sequence_dir).name
    outcome = TaskOutcome(task.tracker, sequence_name)
    try:
        sequence = Sequence(task.sequence_dir)
        tracker = make_tracker(task.tracker, **task.options)
        import sys

        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(1)
        result = tracker.track_sequence(sequence)
        outcome.boxes, outcome.compute_s = result.boxes, result.compute_s
        if task.streaming is not None:
            streamed = stream_track(make_tracker(task.tracker, **task.options), sequence, task.streaming)
            outcome.streaming_boxes = streamed.boxes
            outcome.streaming_updates = int(streamed.info["num_updates"])
    except SiamEventError as exc:
        outcome.error = str(exc)
    except Exception as exc:  # noqa: BLE001 - one broken tracker must not stop the others
        outcome.error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
    return outcome


def _run_all(tasks: list[Task], workers: int, progress: bool):
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), desc="evaluate", unit="run", disable=not progress)
    if workers <= 1:
        with one_thread():
            for task in tasks:
                yield run_task(task)
                bar.update()
    else:
        import multiprocessing

        context = multiprocessing.get_context("spawn")
        with context.Pool(workers, initializer=use_one_thread) as pool:
            for outcome in pool.imap_unordered(run_task, tasks):
                yield outcome
                bar.update()
    bar.close()


def select_sequences(dataset: Dataset, names: list[str] | None) -> tuple[list[Sequence], list[str]]:
    """The sequences to run, and the names of those skipped because their first GT row is NaN.

    A sequence without an init box (e.g. a video simulated without ground truth,
    whose rows are all NaN) cannot be tracked or scored; it is skipped with a
    warning rather than failing every tracker.
    """
    missing = [n for n in names or [] if n not in dataset.names]
    if missing:
        raise SiamEventError(f"{dataset.path}: --sequences names {missing} not found; it holds {dataset.names}")
    candidates = [dataset[n] for n in names] if names else list(dataset)
    chosen = [seq for seq in candidates if np.all(np.isfinite(seq.groundtruth[0]))]
    skipped = [seq.name for seq in candidates if seq not in chosen]
    if skipped:
        warnings.warn(f"{dataset.path}: skipping {skipped}: their first GT row is NaN (no init box)", stacklevel=2)
    if not chosen:
        raise SiamEventError(f"{dataset.path}: no sequence has an init box (every first GT row is NaN)")
    return chosen, skipped


def _write_outcome(out_dir: Path, outcome: TaskOutcome) -> None:
    folder = out_dir / outcome.tracker
    write_boxes(folder / f"{outcome.sequence}.txt", outcome.boxes)
    atomic_write_text(folder / f"{outcome.sequence}_time.txt",
                      "".join(f"{t:.6f}\n" for t in outcome.compute_s))
    if outcome.streaming_boxes is not None:
        write_boxes(out_dir / "streaming" / outcome.tracker / f"{outcome.sequence}.txt", outcome.streaming_boxes)


def run_experiment(
    dataset_dir,
    tracker_names: list[str],
    out_dir,
    *,
    workers: int = 2,
    sequences: list[str] | None = None,
    streaming: StreamingOptions | None = None,
    tracker_options: dict[str, dict] | None = None,
    skip_first: bool = True,
    progress: bool = True,
    on_failure=None,
) -> ExperimentResult:
    """Track, write result files, score, and write ``results.json`` / ``results.md`` / plots.

    ``on_failure(tracker, message)`` is called once per failing tracker (first failure).
    """
    from siamevent.evaluation.plots import save_precision_plot, save_success_plot
    from siamevent.evaluation.report import write_markdown_report

    out_dir = Path(out_dir)
    dataset = Dataset(dataset_dir)
    chosen, skipped = select_sequences(dataset, sequences)
    tracker_options = tracker_options or {}
    tasks = [Task(name, dict(tracker_options.get(name, {})), str(seq.path), streaming)
             for name in tracker_names for seq in chosen]
    by_name = {seq.name: seq for seq in chosen}
    failures: dict[str, str] = {}
    scores: dict[str, TrackerScores] = {}
    compute_totals: dict[str, list[float]] = {}
    for outcome in _run_all(tasks, workers, progress):
        if outcome.error is not None:
            if outcome.tracker not in failures:
                first_line = outcome.error.splitlines()[0]
                failures[outcome.tracker] = f"{outcome.sequence}: {first_line}"
                if on_failure is not None:
                    on_failure(outcome.tracker, failures[outcome.tracker])
            if "\n" in outcome.error:
                atomic_write_text(out_dir / outcome.tracker / f"{outcome.sequence}_error.txt", outcome.error)
            continue
        _write_outcome(out_dir, outcome)
        gt = by_name[outcome.sequence].groundtruth
        entry = scores.setdefault(outcome.tracker, TrackerScores())
        entry.sequences[outcome.sequence] = sequence_curves(outcome.boxes, gt, skip_first=skip_first)
        updates = outcome.compute_s[1:]
        entry.fps[outcome.sequence] = float(len(updates) / updates.sum()) if updates.sum() > 0 else float("inf")
        compute_totals.setdefault(outcome.tracker, [0, 0.0])
        compute_totals[outcome.tracker][0] += len(updates)
        compute_totals[outcome.tracker][1] += float(updates.sum())
        if outcome.streaming_boxes is not None:
            entry.streaming[outcome.sequence] = sequence_curves(outcome.streaming_boxes, gt, skip_first=skip_first)
    # Keep the order the user asked for, and sequences in dataset order.
    ordered = {}
    for name in tracker_names:
        if name in scores:
            entry = scores[name]
            entry.sequences = {s.name: entry.sequences[s.name] for s in chosen if s.name in entry.sequences}
            entry.streaming = {s.name: entry.streaming[s.name] for s in chosen if s.name in entry.streaming}
            # A tracker that failed on some sequences is scored on none: partial means would mislead.
            if len(entry.sequences) == len(chosen):
                ordered[name] = entry
    total_fps = {name: (n / s if s > 0 else float("inf")) for name, (n, s) in compute_totals.items()}
    result = ExperimentResult(out_dir, ordered, failures, skip_first, total_fps)
    payload = result.to_dict()
    payload["dataset"] = str(Path(dataset_dir).resolve())
    payload["sequences"] = [s.name for s in chosen]
    payload["skipped_sequences"] = skipped
    if streaming is not None:
        payload["streaming_options"] = {"speed_factor": streaming.speed_factor, "min_step_us": streaming.min_step_us}
    atomic_write_text(out_dir / "results.json", json.dumps(payload, indent=2, allow_nan=True) + "\n")
    write_markdown_report(result, out_dir / "results.md", [s.name for s in chosen])
    if ordered:
        save_success_plot({n: s.overall for n, s in ordered.items()}, out_dir / "success_plot.png")
        save_precision_plot({n: s.overall for n, s in ordered.items()}, out_dir / "precision_plot.png")
    return result


def score_siamevent_variant(dataset_dir, out_dir, options: dict, label: str, *, workers: int = 2):
    """Run the ``siamevent`` tracker with ``options`` (weights, ablation switches) on a dataset.

    Returns ``(Scores, fps)`` of the overall result, or None when the tracker failed
    (the failure is printed once on stderr, prefixed by ``label``). The ablation
    scripts (Tables III and IV) are one call of this per row.
    """
    import sys

    result = run_experiment(dataset_dir, ["siamevent"], out_dir, workers=workers,
                            tracker_options={"siamevent": options}, progress=sys.stderr.isatty(),
                            on_failure=lambda tracker, msg: print(f"{label} failed: {msg}", file=sys.stderr))
    if "siamevent" not in result.trackers:
        return None
    return result.trackers["siamevent"].overall.scores(), result.total_fps["siamevent"]
