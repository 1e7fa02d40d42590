"""Score result folders that are already written, by any tracker, without tracking again.

``score_results(results_dir, dataset, out_dir)`` reads each tracker's result files (the
layouts of :mod:`siamevent.evaluation.result_files`: ours, got10k's and pysot's), takes the
ground truth from ``dataset`` (a folder of siamevent sequences, or a benchmark folder read
in place: :func:`~siamevent.evaluation.experiment.open_dataset`), and writes the reports
``evaluate`` writes: ``results.json``, ``results.md`` and the two plots (and, with
``export="got10k"``, got10k's layout). It never writes into a tracker's folder.
"""

from __future__ import annotations

import json
from pathlib import Path

from siamevent.errors import SiamEventError
from siamevent.evaluation.experiment import TaskOutcome, export_results, open_dataset, score_outcomes, write_reports
from siamevent.evaluation.result_files import find_result, read_result
from siamevent.io_utils import check_output_folder, exclusive_lock

#: ``results.json`` of a score run names the results it scored under this key (so a later score may replace it)
SCORED_FROM = "scored_from"
LOCK_FILE = ".siamevent-score.lock"


def tracker_folders(results_dir: Path, names: list[str] | None, sequences: list[str]) -> dict[str, Path]:
    """``{tracker: folder}``: the ``names`` asked for, or every subfolder holding a result of one of
    ``sequences``; ``results_dir`` itself when it is one tracker's folder."""
    if not results_dir.is_dir():
        raise SiamEventError(f"--results {results_dir}: folder not found")

    def holds_results(folder: Path) -> bool:
        return any(find_result(folder, name) is not None for name in sequences)

    if names:
        folders = {name: results_dir / name for name in names}
        if len(names) == 1 and not folders[names[0]].is_dir() and results_dir.name == names[0]:
            folders[names[0]] = results_dir
        missing = [name for name, folder in folders.items() if not folder.is_dir()]
        if missing:
            raise SiamEventError(f"--results {results_dir}: no folder for tracker(s) {missing}")
        return folders
    found = {entry.name: entry for entry in sorted(results_dir.iterdir())
             if entry.is_dir() and not entry.name.startswith(".") and holds_results(entry)}
    if not found and holds_results(results_dir):
        found = {results_dir.name: results_dir}
    if not found:
        raise SiamEventError(f"--results {results_dir}: no tracker folder holds a result of the dataset's "
                             f"sequences (e.g. {sequences[0]}.txt or {sequences[0]}/{sequences[0]}_001.txt)")
    return found


def _check_out_dir(out_dir: Path, results_dir: Path, folders: dict[str, Path]) -> None:
    """Write into neither the results folder nor a tracker's, and replace only reports a score run wrote."""
    if out_dir.resolve() in {results_dir.resolve(), *(folder.resolve() for folder in folders.values())}:
        raise SiamEventError(f"--out {out_dir}: is the --results folder or a tracker's; choose another --out")
    report = out_dir / "results.json"
    if not report.is_file():
        return
    try:
        previous = json.loads(report.read_text()).get(SCORED_FROM)
    except (OSError, ValueError, AttributeError):
        previous = None
    if previous is None:
        raise SiamEventError(f"--out {out_dir}: holds a results.json that siamevent score did not write; "
                             "choose another --out")


def score_results(results_dir, dataset, out_dir, *, trackers: list[str] | None = None, format: str | None = None,
                  split: str | None = None, polygon_rule: str = "axis", sequences: list[str] | None = None,
                  box_origin: int = 0, first_row: str = "skip", export: str | None = None, on_failure=None):
    """Score every tracker's results in ``results_dir`` against ``dataset``'s GT; see the module doc.

    ``box_origin`` is the frame of the boxes in the result files (1 for results written against
    OTB's 1-based GT, as got10k and pysot write them). A tracker with a missing or mismatched
    file is reported once (``on_failure(tracker, message)``) and not scored.
    """
    results_dir, out_dir = Path(results_dir), Path(out_dir)
    if box_origin not in (0, 1):
        raise SiamEventError(f"--box-origin {box_origin}: choose 0 or 1")
    chosen = list(open_dataset(dataset, format, split, polygon_rule))
    if sequences:
        unknown = sorted(set(sequences) - {s.name for s in chosen})
        if unknown:
            raise SiamEventError(f"--sequences names {unknown} not in {dataset}")
        chosen = [s for s in chosen if s.name in set(sequences)]
    gt = {seq.name: seq.groundtruth for seq in chosen}
    folders = tracker_folders(results_dir, trackers, list(gt))
    check_output_folder(out_dir, "--out")
    with exclusive_lock(out_dir / LOCK_FILE, f"--out {out_dir}"):
        _check_out_dir(out_dir, results_dir, folders)
        outcomes = []
        for tracker, folder in folders.items():
            for name, boxes_gt in gt.items():
                try:
                    boxes, seconds = read_result(folder, name, len(boxes_gt), box_origin)
                except SiamEventError as exc:
                    outcomes.append(TaskOutcome(tracker, name, error=str(exc)))
                    continue
                outcomes.append(TaskOutcome(tracker, name, boxes=boxes, compute_s=seconds))
        result = score_outcomes(outcomes, list(folders), chosen, out_dir, first_row=first_row, on_failure=on_failure)
        payload = {"dataset": str(Path(dataset).resolve()), "sequences": list(gt), "skipped_sequences": [],
                   SCORED_FROM: {tracker: str(folder.resolve()) for tracker, folder in folders.items()},
                   "box_origin": box_origin, "protocol": {"name": "ope"}}
        write_reports(out_dir, result, payload, list(gt))
        if export == "got10k":
            export_results(out_dir / "got10k", list(folders), chosen, result)
    return result
