"""Run trackers over a dataset of sequence directories and score them (got10k ``ExperimentOTB`` style).

Outputs under ``out_dir``::

    <tracker>/<sequence>.txt          x,y,w,h per GT row (got10k result file)
    <tracker>/<sequence>_time.txt     seconds of compute per GT row
    <tracker>/<sequence>_state.txt    the tracker's confidence,state per GT row
    <tracker>/<sequence>_start<R>.txt, _start<R>_time.txt   TRE (``protocol``): the run started at GT row R
    <tracker>/<sequence>_sre_<shift>.txt, _sre_<shift>_time.txt   SRE: the run from a perturbed init box
    streaming/<tracker>/<sequence>.txt   with ``streaming=True``: the boxes available at each GT time
    results.json, results.md, success_plot.png, precision_plot.png
    shards/K-of-N/results.json, results.md   a ``shard``'s scores (its sequences only)
    got10k/   with ``export="got10k"``: got10k's OTB layout (:mod:`siamevent.evaluation.export`)

Boxes are written with 3 decimals and scored as read back from the files.

Sequences run in parallel in worker processes (spawn context, one torch/OpenCV
thread each, so two workers on two cores do not oversubscribe). A tracker that
cannot be built (e.g. missing weights) or fails on a sequence is reported by one
line and left out of the scores; the other trackers still run.
"""

from __future__ import annotations

import itertools
import json
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Dataset, Sequence
from siamevent.errors import SiamEventError
from siamevent.evaluation.metrics import (
    FIRST_ROW_RULES,
    Curves,
    apply_first_row,
    mean_curves,
    pooled_curves,
    sequence_curves,
)
from siamevent.evaluation.protocol import Protocol, Run
from siamevent.evaluation.registry import make_tracker
from siamevent.evaluation.streaming import StreamingOptions, stream_track
from siamevent.io_utils import atomic_write_text
from siamevent.shards import Shard
from siamevent.threads import one_thread, use_one_thread


@dataclass(frozen=True)
class Task:
    tracker: str
    options: dict
    sequence_dir: str
    streaming: StreamingOptions | None
    #: where the run starts (TRE's segments, SRE's init boxes; OPE's by default)
    run: Run = Run()
    #: a benchmark's sequence read in place (siamevent.data.benchmarks); None for a sequence directory
    benchmark_sequence: object | None = None


@dataclass
class TaskOutcome:
    tracker: str
    sequence: str
    run: Run = Run()
    boxes: np.ndarray | None = None
    compute_s: np.ndarray | None = None
    streaming_boxes: np.ndarray | None = None
    streaming_updates: int = 0
    error: str | None = None
    confidence: np.ndarray | None = None
    states: np.ndarray | None = None


@dataclass
class TrackerScores:
    """Offline (and optionally streaming) curves of one tracker: overall and per sequence."""

    sequences: dict[str, Curves] = field(default_factory=dict)
    fps: dict[str, float] = field(default_factory=dict)
    streaming: dict[str, Curves] = field(default_factory=dict)
    #: TRE only: the curves of the runs from row 0 (what OPE scores)
    one_pass: dict[str, Curves] = field(default_factory=dict)

    @property
    def overall(self) -> Curves:
        return mean_curves(list(self.sequences.values()))

    @property
    def overall_one_pass(self) -> Curves | None:
        return mean_curves(list(self.one_pass.values())) if self.one_pass else None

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
    protocol: Protocol = Protocol()
    #: the first-row rule scored (metrics.FIRST_ROW_RULES); ``skip_first`` is ``first_row == "skip"``
    first_row: str = "skip"
    #: each tracker's runs from row 0: ``{tracker: {sequence: TaskOutcome}}`` (boxes and times as scored)
    first_runs: dict = field(default_factory=dict)
    #: per tracker, :func:`failure_analysis` of its runs from row 0
    failure_analysis: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        out = {"skip_first": self.skip_first, "first_row": self.first_row, "trackers": {}, "failures": self.failures}
        for name, scores in self.trackers.items():
            entry = {
                "overall": {**scores.overall.scores().to_dict(), "fps": self.total_fps[name]},
                "sequences": {
                    seq: {**curves.scores().to_dict(), "fps": scores.fps[seq]}
                    for seq, curves in scores.sequences.items()
                },
            }
            if scores.one_pass:
                entry["ope"] = {
                    "overall": scores.overall_one_pass.scores().to_dict(),
                    "sequences": {seq: c.scores().to_dict() for seq, c in scores.one_pass.items()},
                }
            if scores.streaming:
                entry["streaming"] = {
                    "overall": scores.overall_streaming.scores().to_dict(),
                    "sequences": {seq: c.scores().to_dict() for seq, c in scores.streaming.items()},
                }
            if name in self.failure_analysis:
                entry["failure_analysis"] = self.failure_analysis[name]
            out["trackers"][name] = entry
        return out


def run_task(task: Task) -> TaskOutcome:
    """Build the tracker fresh, track one sequence (offline, then streaming), never raise."""
    sequence_name = Path(task.sequence_dir).name
    outcome = TaskOutcome(task.tracker, sequence_name, task.run)
    try:
        # Trackers read their windows from events.h5 or the benchmark's raw file (bounded memory).
        sequence = (task.benchmark_sequence if task.benchmark_sequence is not None
                    else Sequence(task.sequence_dir, stream_events=True))
        tracker = make_tracker(task.tracker, **task.options)
        import sys

        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(1)
        result = task.run.track(tracker, sequence)
        outcome.boxes, outcome.compute_s = result.boxes, result.compute_s
        outcome.confidence, outcome.states = result.confidence, result.states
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


def open_dataset(dataset_dir, format: str | None = None, split: str | None = None, polygon_rule: str = "axis"):
    """A directory of sequence directories (:class:`Dataset`), or a benchmark read in place in its
    own layout (``format``, detected when None and ``dataset_dir`` is not one of ours)."""
    from siamevent.data.benchmarks import open_benchmark
    from siamevent.data.sequence import is_project_dataset

    if format is None and is_project_dataset(dataset_dir):
        return Dataset(dataset_dir, split=split)
    return open_benchmark(dataset_dir, format, split=split, polygon_rule=polygon_rule)


def select_sequences(dataset, names: list[str] | None) -> tuple[list[Sequence], list[str]]:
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


#: written first into --out: what this run computes, so a later run knows whether it may resume
SETTINGS_FILE = "evaluate_settings.json"
LOCK_FILE = ".siamevent-evaluate.lock"
#: files a run writes at the top of --out (tracker folders and streaming/ besides)
TOP_LEVEL_OUTPUTS = ("results.json", "results.md", "success_plot.png", "precision_plot.png", SETTINGS_FILE)


def _fingerprint(value):
    """Options as recorded: an existing file (weights) also by size and mtime, so retrained
    weights written to the same path do not count as the same setting."""
    if isinstance(value, dict):
        return {k: _fingerprint(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_fingerprint(v) for v in value]
    if isinstance(value, str) and len(value) < 4096 and Path(value).is_file():
        stat = Path(value).stat()
        return {"file": str(Path(value).resolve()), "bytes": stat.st_size, "mtime_ns": stat.st_mtime_ns}
    return value


def experiment_settings(dataset_dir, tracker_names, sequences, tracker_options, skip_first, streaming,
                        protocol: Protocol = Protocol(), first_row: str | None = None) -> dict:
    """What decides the results; two runs with equal settings may share an --out.

    The first-row rule is recorded only when it is ``gt`` (``skip_first`` says the others),
    so the settings of earlier runs still match.
    """
    from siamevent import __version__

    return {**protocol.settings(), **({"first_row": "gt"} if first_row == "gt" else {}),
        "siamevent_version": __version__,
        "dataset": str(Path(dataset_dir).resolve()),
        "trackers": list(tracker_names),
        "sequences": list(sequences),
        "tracker_options": _fingerprint({name: tracker_options.get(name, {}) for name in tracker_names}),
        "skip_first": bool(skip_first),
        "streaming": None if streaming is None else
        {"speed_factor": streaming.speed_factor, "min_step_us": streaming.min_step_us},
    }


def recorded_settings(out_dir: Path) -> dict | None:
    """The settings of the run whose results ``out_dir`` holds; None when it holds none.

    ``{}`` stands for results without recorded settings (written before settings were
    recorded, or damaged): they cannot be matched, so they are never resumed.
    """
    for name in (SETTINGS_FILE, "results.json"):
        path = out_dir / name
        if path.is_file():
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                return {}
            settings = data if name == SETTINGS_FILE else data.get("settings")
            return settings if isinstance(settings, dict) else {}
    return None


def _remove_previous_run(out_dir: Path, tracker_names) -> None:
    """Delete what an evaluation writes, and nothing else a user keeps in --out."""
    import shutil

    from siamevent.evaluation.registry import TRACKER_NAMES

    for name in TOP_LEVEL_OUTPUTS:
        (out_dir / name).unlink(missing_ok=True)
    for name in {"streaming", "shards", "got10k", *TRACKER_NAMES, *tracker_names}:
        folder = out_dir / name
        if folder.is_dir() and not folder.is_symlink():
            shutil.rmtree(folder)


def prepare_out_dir(out_dir: Path, settings: dict, tracker_names, overwrite: bool) -> bool:
    """Make ``out_dir`` ready for a run with ``settings``; True when earlier results may be resumed."""
    previous = recorded_settings(out_dir)
    if previous is not None and overwrite:
        _remove_previous_run(out_dir, tracker_names)
        previous = None
    if previous is not None and previous != settings:
        differing = sorted(k for k in set(previous) | set(settings) if previous.get(k) != settings.get(k))
        what = f"differs in {', '.join(differing)}" if previous else "has no recorded settings"
        raise SiamEventError(
            f"--out {out_dir}: holds the results of another evaluation (its {SETTINGS_FILE} {what}); "
            "pass --overwrite to replace them, or choose another --out"
        )
    atomic_write_text(out_dir / SETTINGS_FILE, json.dumps(settings, indent=2) + "\n")
    return previous is not None


def _result_paths(out_dir: Path, task: Task) -> tuple[Path, Path, Path | None]:
    """Where ``task``'s boxes, times and (streaming) boxes are written."""
    sequence = Path(task.sequence_dir).name
    stem = task.run.stem(sequence)
    streaming = out_dir / "streaming" / task.tracker / f"{sequence}.txt" if task.streaming is not None else None
    return out_dir / task.tracker / f"{stem}.txt", out_dir / task.tracker / f"{stem}_time.txt", streaming


def _read_outcome(out_dir: Path, task: Task, num_rows: int) -> tuple[TaskOutcome | None, str]:
    """The outcome written for ``task``, if it is whole (one row per GT row), else ``(None, why not)``."""
    from siamevent.data.sequence import read_boxes
    from siamevent.evaluation.result_files import read_times

    paths = _result_paths(out_dir, task)
    missing = [p for p in paths if p is not None and not p.is_file()]
    if missing:
        return None, f"{missing[0].name} missing"
    boxes_path, time_path, streaming_path = paths
    try:
        boxes = read_boxes(boxes_path)
        compute = read_times(time_path)
        streamed = read_boxes(streaming_path) if streaming_path is not None else None
    except (SiamEventError, ValueError, OSError) as exc:
        return None, " ".join(str(exc).split())
    for path, rows in ((boxes_path, boxes), (time_path, compute), (streaming_path, streamed)):
        if rows is not None and len(rows) != num_rows:
            return None, f"{path.name} has {len(rows)} rows where the GT has {num_rows}"
    sequence = Path(task.sequence_dir).name
    confidence, states = read_states(_state_path(out_dir, task), num_rows)
    return TaskOutcome(task.tracker, sequence, task.run, boxes=boxes, compute_s=compute,
                       streaming_boxes=streamed, confidence=confidence, states=states), ""


def _state_path(out_dir: Path, task: Task) -> Path:
    """Where ``task``'s confidence,state rows are written."""
    return out_dir / task.tracker / f"{task.run.stem(Path(task.sequence_dir).name)}_state.txt"


def read_states(path: Path, num_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """``(confidence, states)`` of a ``_state.txt`` file; NaN and "tracked" where it is missing or short."""
    confidence, states = np.full(num_rows, np.nan), np.full(num_rows, "tracked", dtype=object)
    try:
        rows = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
    except OSError:
        return confidence, states
    if len(rows) == num_rows and all(len(r) == 2 for r in rows):
        confidence[:] = [float(r[0]) for r in rows]
        states[:] = [r[1].strip() for r in rows]
    return confidence, states


def _move_aside_unusable(out_dir: Path, task: Task, why: str) -> None:
    """A result file that is about to be tracked anew was not written whole by a run of these settings:
    keep it, under another name, rather than write over it (one warning line per run)."""
    from siamevent.evaluation.result_files import move_aside

    paths = [p for p in (*_result_paths(out_dir, task), _state_path(out_dir, task))
             if p is not None and (p.is_file() or p.is_symlink())]
    if paths:
        moved = [move_aside(path).name for path in paths]
        warnings.warn(f"{paths[0]}: not a whole result of this evaluation ({why}); kept as "
                      f"{', '.join(moved)}, tracking anew", stacklevel=3)


def _write_outcome(out_dir: Path, outcome: TaskOutcome, task: Task, num_rows: int) -> TaskOutcome:
    """Write ``outcome``'s files and return them as read back, so a result scores what its files hold
    (a resumed run then scores the same)."""
    from siamevent.evaluation.result_files import write_result_boxes, write_times

    boxes_path, time_path, streaming_path = _result_paths(out_dir, task)
    write_result_boxes(boxes_path, outcome.boxes)
    write_times(time_path, outcome.compute_s)
    if streaming_path is not None:
        write_result_boxes(streaming_path, outcome.streaming_boxes)
    if outcome.states is not None:
        atomic_write_text(_state_path(out_dir, task),
                          "".join(f"{c:.4f},{s}\n" for c, s in zip(outcome.confidence, outcome.states)))
    written, why = _read_outcome(out_dir, task, num_rows)
    if written is None:
        raise SiamEventError(f"{boxes_path}: cannot be read back after writing ({why})")
    written.streaming_updates = outcome.streaming_updates
    return written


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
    overwrite: bool = False,
    on_resume=None,
    protocol: Protocol = Protocol(),
    first_row: str | None = None,
    shard: Shard | None = None,
    export: str | None = None,
    format: str | None = None,
    split: str | None = None,
    polygon_rule: str = "axis",
) -> ExperimentResult:
    """Track, write result files, score, and write ``results.json`` / ``results.md`` / plots.

    ``dataset_dir`` is a directory of sequence directories, or a benchmark in its own layout
    (``format``, ``split``, ``polygon_rule``: :func:`open_dataset`).

    ``on_failure(tracker, message)`` is called once per failing tracker (first failure).

    ``out_dir`` is locked for the run (a second run into it fails at once). If it holds
    another run's results, they are resumed when that run's settings
    (:data:`SETTINGS_FILE`) equal these, replaced with ``overwrite``, and otherwise
    refused. ``on_resume(count)`` is told how many results were reused. A result file
    that is not reused (not whole, or in an ``out_dir`` of no recorded settings) is moved
    aside to ``NAME.moved`` with a warning, never written over.

    ``protocol`` is OTB's OPE (one run per sequence, the default), TRE (a run from each
    segment's start) or SRE (runs from perturbed init boxes; :mod:`siamevent.evaluation.protocol`);
    only OPE runs the streaming evaluation.

    ``first_row`` (:data:`~siamevent.evaluation.metrics.FIRST_ROW_RULES`) overrides
    ``skip_first``: ``"gt"`` scores the first row as the GT box, as got10k's OTB report does.

    ``shard`` runs only its part of the sequences (:class:`siamevent.shards.Shard`): shards of
    one evaluation may run at once into the same ``out_dir``, each writing its scores to
    ``out_dir/shards/K-of-N/``; the same call without ``shard`` then reuses all their results
    and writes the evaluation's ``results.json``.

    ``export="got10k"`` also writes the OPE results in got10k's OTB layout under
    ``out_dir/got10k/`` (:mod:`siamevent.evaluation.export`).
    """
    from siamevent.io_utils import check_output_folder, exclusive_lock, remove_stale_temporaries

    out_dir = Path(out_dir)
    first_row = first_row or ("skip" if skip_first else "keep")
    if first_row not in FIRST_ROW_RULES:
        raise SiamEventError(f"--first-row {first_row}: choose from {list(FIRST_ROW_RULES)}")
    skip_first = first_row == "skip"
    if export not in (None, "got10k"):
        raise SiamEventError(f"--export {export}: the one export layout is 'got10k'")
    if shard is not None and overwrite:
        raise SiamEventError("--overwrite with --shard would delete the other shards' results; "
                             "clear --out once before starting the shards")
    if export is not None and protocol.name == "sre":
        raise SiamEventError("--export writes the runs from the GT init box, which SRE does not make; "
                             "use --protocol ope or tre")
    if shard is not None and export is not None:
        raise SiamEventError("--export with --shard would export one shard's sequences; export in the merge "
                             "(the same command without --shard)")
    if protocol.name != "ope" and streaming is not None:
        raise SiamEventError("the streaming evaluation runs once per sequence (OPE); drop --streaming "
                             "or use --protocol ope")
    dataset = open_dataset(dataset_dir, format, split, polygon_rule)
    chosen, skipped = select_sequences(dataset, sequences)
    benchmark = getattr(dataset, "format", None)
    for seq in chosen if benchmark else ():
        seq.timestamps_us  # read once here (a pass over the events file), not in every task
    tracker_options = tracker_options or {}
    check_output_folder(out_dir, "--out")
    lock = LOCK_FILE if shard is None else f"{LOCK_FILE}.shard-{shard.label}"
    with exclusive_lock(out_dir / lock, f"--out {out_dir}"):
        settings = experiment_settings(dataset_dir, tracker_names, [s.name for s in chosen], tracker_options,
                                       skip_first, streaming, protocol, first_row)
        if benchmark or split:
            settings["dataset_layout"] = {"format": benchmark or "sequences", "split": split,
                                          **({"polygon_rule": polygon_rule} if benchmark else {})}
        resume = prepare_out_dir(out_dir, settings, tracker_names, overwrite)
        if shard is None:
            # a killed run's half-written files (the lock says no writer is alive; a shard's lock
            # does not say that of the other shards, so only the whole run clears them)
            for folder in [out_dir, *(out_dir / name for name in tracker_names)]:
                if folder.is_dir():
                    remove_stale_temporaries(folder)
        else:
            mine = set(shard.select([seq.name for seq in chosen]))
            if not mine:
                warnings.warn(f"--shard {shard.index}/{shard.count}: no sequence falls in this shard (there are "
                              f"{len(chosen)}); nothing to do", stacklevel=2)
                return ExperimentResult(out_dir, {}, {}, skip_first, {}, protocol, first_row)
            chosen = [seq for seq in chosen if seq.name in mine]
        return _run_locked(dataset_dir, tracker_names, out_dir, chosen, skipped, settings, resume, workers=workers,
                           streaming=streaming, tracker_options=tracker_options, first_row=first_row,
                           progress=progress, on_failure=on_failure, on_resume=on_resume, protocol=protocol,
                           shard=shard, export=export)


def _run_locked(dataset_dir, tracker_names, out_dir: Path, chosen, skipped, settings, resume, *, workers,
                streaming, tracker_options, first_row, progress, on_failure, on_resume,
                protocol: Protocol, shard, export) -> ExperimentResult:
    runs_of = {seq.name: protocol.runs(seq.groundtruth) for seq in chosen}
    tasks = [Task(name, dict(tracker_options.get(name, {})), str(seq.path), streaming, run,
                  None if isinstance(seq, Sequence) else seq)
             for name in tracker_names for seq in chosen for run in runs_of[seq.name]]
    by_name = {seq.name: seq for seq in chosen}

    def num_rows(task: Task) -> int:
        return len(by_name[Path(task.sequence_dir).name].groundtruth) - task.run.start_row

    resumed, to_track = [], []
    for task in tasks:
        outcome, why = _read_outcome(out_dir, task, num_rows(task)) if resume else (None, "no run of these "
                                                                                   "settings wrote it")
        if outcome is not None:
            resumed.append(outcome)
        else:
            _move_aside_unusable(out_dir, task, why)
            to_track.append(task)
    if resume and on_resume is not None:
        on_resume(len(resumed))
    task_of = {(t.tracker, Path(t.sequence_dir).name, t.run): t for t in to_track}

    def written(outcome: TaskOutcome) -> TaskOutcome:
        task = task_of[(outcome.tracker, outcome.sequence, outcome.run)]
        return _write_outcome(out_dir, outcome, task, num_rows(task))

    def record_error(outcome: TaskOutcome) -> None:
        if "\n" in outcome.error:
            atomic_write_text(out_dir / outcome.tracker / f"{outcome.run.stem(outcome.sequence)}_error.txt",
                              outcome.error)

    fresh = (outcome if outcome.error is not None else written(outcome)
             for outcome in _run_all(to_track, workers, progress))
    result = score_outcomes(itertools.chain(resumed, fresh), tracker_names, chosen, out_dir,
                            first_row=first_row, protocol=protocol, runs_of=runs_of,
                            on_failure=on_failure, on_error=record_error)
    payload = {"dataset": str(Path(dataset_dir).resolve()), "sequences": [s.name for s in chosen],
               "skipped_sequences": skipped, "settings": settings, "resumed_results": len(resumed),
               "protocol": protocol.summary(runs_of)}
    if streaming is not None:
        payload["streaming_options"] = {"speed_factor": streaming.speed_factor, "min_step_us": streaming.min_step_us}
    if shard is not None:
        payload["shard"] = shard.label
    write_reports(out_dir if shard is None else out_dir / "shards" / shard.label, result, payload,
                  [s.name for s in chosen], plots=shard is None)
    if export == "got10k":
        export_results(out_dir / "got10k", tracker_names, chosen, result)
    return result


def score_outcomes(outcomes, tracker_names, chosen, out_dir: Path, *, first_row: str, protocol: Protocol = Protocol(),
                   runs_of=None, on_failure=None, on_error=None) -> ExperimentResult:
    """Score ``outcomes`` (each tracker's runs on each of the ``chosen`` sequences).

    A tracker with an error on any run is reported once (``on_failure``) and scored on
    nothing (a mean over a subset would mislead). ``compute_s=None`` (no time file) gives
    an fps of NaN.
    """
    runs_of = runs_of or {seq.name: [Run()] for seq in chosen}
    skip_first = first_row == "skip"
    by_name = {seq.name: seq for seq in chosen}
    failures: dict[str, str] = {}
    scores: dict[str, TrackerScores] = {}
    compute_totals: dict[str, list[float]] = {}
    finished_runs: dict[tuple[str, str], dict[Run, np.ndarray]] = {}
    first_runs: dict[str, dict[str, TaskOutcome]] = {}  # the runs from row 0, for the failure analysis
    sequence_compute: dict[tuple[str, str], list[float]] = {}  # updates and their seconds, over all runs

    def scored(boxes, gt):
        pred = apply_first_row(boxes, gt, first_row)
        return sequence_curves(pred, gt, skip_first=skip_first)

    for outcome in outcomes:
        if outcome.error is not None:
            if outcome.tracker not in failures:
                first_line = outcome.error.splitlines()[0]
                failures[outcome.tracker] = f"{outcome.sequence}: {first_line}"
                if on_failure is not None:
                    on_failure(outcome.tracker, failures[outcome.tracker])
            if on_error is not None:
                on_error(outcome)
            continue
        gt = by_name[outcome.sequence].groundtruth
        entry = scores.setdefault(outcome.tracker, TrackerScores())
        updates = outcome.compute_s[1:] if outcome.compute_s is not None else np.full(len(outcome.boxes) - 1, np.nan)
        for totals in (sequence_compute.setdefault((outcome.tracker, outcome.sequence), [0, 0.0]),
                       compute_totals.setdefault(outcome.tracker, [0, 0.0])):
            totals[0] += len(updates)
            totals[1] += float(updates.sum())
        if outcome.streaming_boxes is not None:
            entry.streaming[outcome.sequence] = scored(outcome.streaming_boxes, gt)
        if outcome.run == Run():
            first_runs.setdefault(outcome.tracker, {})[outcome.sequence] = outcome
        runs = finished_runs.setdefault((outcome.tracker, outcome.sequence), {})
        runs[outcome.run] = outcome.boxes
        if protocol.name == "tre" and outcome.run == Run():
            entry.one_pass[outcome.sequence] = scored(outcome.boxes, gt)
        if len(runs) == len(runs_of[outcome.sequence]):
            entry.sequences[outcome.sequence] = pooled_curves(
                [(apply_first_row(runs[run], gt[run.start_row:], first_row), gt[run.start_row:])
                 for run in runs_of[outcome.sequence]], skip_first=skip_first)

    def rate(count, seconds):
        return count / seconds if seconds > 0 else (float("nan") if np.isnan(seconds) else float("inf"))

    # Keep the order the user asked for, and sequences in dataset order.
    ordered = {}
    for name in tracker_names:
        if name in scores and name not in failures:
            entry = scores[name]
            entry.fps = {seq: rate(n, s) for (tracker, seq), (n, s) in sequence_compute.items() if tracker == name}
            entry.sequences = {s.name: entry.sequences[s.name] for s in chosen if s.name in entry.sequences}
            entry.one_pass = {s.name: entry.one_pass[s.name] for s in chosen if s.name in entry.one_pass}
            entry.streaming = {s.name: entry.streaming[s.name] for s in chosen if s.name in entry.streaming}
            if len(entry.sequences) == len(chosen):
                ordered[name] = entry
    total_fps = {name: rate(n, s) for name, (n, s) in compute_totals.items()}
    analysis = {name: failure_analysis(first_runs.get(name, {}), by_name, skip_first) for name in ordered}
    return ExperimentResult(out_dir, ordered, failures, skip_first, total_fps, protocol, first_row, first_runs,
                            analysis)


def write_reports(report_dir: Path, result: ExperimentResult, payload: dict, sequence_names: list[str], *,
                  plots: bool = True) -> None:
    """``results.json`` (the scores, then ``payload``), ``results.md`` and, with ``plots``, the two plots."""
    from siamevent.evaluation.plots import save_precision_plot, save_success_plot
    from siamevent.evaluation.report import write_markdown_report

    data = {**result.to_dict(), **payload}
    atomic_write_text(report_dir / "results.json", json.dumps(data, indent=2, allow_nan=True) + "\n")
    write_markdown_report(result, report_dir / "results.md", sequence_names)
    if plots and result.trackers:
        of = f" of {result.protocol.name.upper()}"  # as OTB titles them: "Success plots of OPE"
        overall = {n: s.overall for n, s in result.trackers.items()}
        save_success_plot(overall, report_dir / "success_plot.png", "Success plot" + of)
        save_precision_plot(overall, report_dir / "precision_plot.png", "Precision plot" + of)


def export_results(export_dir: Path, tracker_names, chosen, result: ExperimentResult) -> Path:
    """The scored trackers' runs from row 0 in got10k's OTB layout under ``export_dir``."""
    from siamevent.evaluation.export import export_got10k

    results = {name: {seq.name: (result.first_runs[name][seq.name].boxes, result.first_runs[name][seq.name].compute_s)
                      for seq in chosen}
               for name in tracker_names if name in result.trackers}
    return export_got10k(export_dir, results, {seq.name: seq.groundtruth for seq in chosen})


def failure_analysis(outcomes: dict[str, TaskOutcome], sequences: dict[str, Sequence], skip_first: bool) -> dict:
    """:mod:`siamevent.evaluation.failures` of one tracker's runs from row 0, keyed by sequence."""
    from siamevent.evaluation.failures import loss_scores, sequence_failure, summarise

    per = {name: sequence_failure(o.boxes, sequences[name].groundtruth, skip_first=skip_first)
           for name, o in outcomes.items()}
    predictions = [loss_scores(o.boxes, sequences[name].groundtruth, o.confidence, o.states, skip_first=skip_first)
                   for name, o in outcomes.items() if o.states is not None]
    ordered = {name: per[name].to_dict() for name in sequences if name in per}
    return {"summary": summarise(per, predictions), "sequences": ordered}


def score_siamevent_variant(dataset_dir, out_dir, options: dict, label: str, *, workers: int = 2,
                            protocol: Protocol = Protocol(), tracker: str = "siamevent"):
    """Run the ``siamevent`` tracker (or another Siamese one of the registry, ``tracker``) with
    ``options`` (weights, ablation switches, tracker settings) on a dataset.

    Returns ``(Scores, fps)`` of the overall result, or None when the tracker failed
    (the failure is printed once on stderr, prefixed by ``label``). The ablation
    scripts (Tables III and IV) are one call of this per row.
    """
    import sys

    result = run_experiment(dataset_dir, [tracker], out_dir, workers=workers,
                            tracker_options={tracker: options}, progress=sys.stderr.isatty(), protocol=protocol,
                            overwrite=True,  # each variant's folder is re-scored whole, as before
                            on_failure=lambda name, msg: print(f"{label} failed: {msg}", file=sys.stderr))
    if tracker not in result.trackers:
        return None
    return result.trackers[tracker].overall.scores(), result.total_fps[tracker]
