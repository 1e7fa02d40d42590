"""Markdown tables shaped like the paper's Table I (overall) and Table II (per sequence)."""

from __future__ import annotations

from pathlib import Path

from siamevent.evaluation.metrics import Scores
from siamevent.io_utils import atomic_write_text

#: how results.md says what was done with each run's first row (metrics.FIRST_ROW_RULES)
FIRST_ROW_WORDS = {"skip": "excluded", "keep": "included", "gt": "included as the GT box (got10k's OTB rule)"}
PAPER_METRICS = (("Success score", "success_score"), ("Precision score", "precision_score"),
                 ("Success rate", "success_rate"))


def overall_table(rows: dict[str, Scores], fps: dict[str, float] | None = None) -> str:
    """Table I: one row per tracker."""
    header = "| Tracker | Success score | Precision score | Success rate | Precision@20px | Norm. precision |"
    rule = "|---|---|---|---|---|---|"
    if fps is not None:
        header += " FPS |"
        rule += "---|"
    lines = [header, rule]
    for name, s in rows.items():
        line = (f"| {name} | {s.success_score:.3f} | {s.precision_score:.3f} | {s.success_rate:.3f} | "
                f"{s.precision_20:.3f} | {s.normalized_precision:.3f} |")
        if fps is not None:
            line += f" {fps.get(name, float('nan')):.1f} |"
        lines.append(line)
    return "\n".join(lines)


def per_sequence_table(per_tracker: dict[str, tuple[dict[str, Scores], Scores]], sequence_names: list[str]) -> str:
    """Table II: tracker x metric rows, one column per sequence plus Overall."""
    lines = ["| Tracker | Metric | " + " | ".join(sequence_names) + " | Overall |",
             "|---|---|" + "---|" * (len(sequence_names) + 1)]
    for name, (sequences, overall) in per_tracker.items():
        for k, (label, attr) in enumerate(PAPER_METRICS):
            cells = [f"{getattr(sequences[s], attr):.3f}" if s in sequences else "-" for s in sequence_names]
            lines.append(f"| {name if k == 0 else ''} | {label} | " + " | ".join(cells)
                         + f" | {getattr(overall, attr):.3f} |")
    return "\n".join(lines)


def experiment_markdown(result, sequence_names: list[str]) -> str:
    protocol = result.protocol.name
    described = {
        "ope": "Protocol: OPE (one run per sequence). First frame (init box)",
        "tre": (f"Protocol: TRE, {result.protocol.segments} segments per sequence, each run from a segment's "
                "start to the sequence's end, their rows pooled per sequence. Every run's first frame (its init box)"),
        "sre": ("Protocol: SRE, twelve runs per sequence from init boxes shifted by 10 % of their size or "
                "scaled by 0.8-1.2, their rows pooled per sequence. Every run's first frame (its init box)"),
    }[protocol]
    parts = ["# Evaluation results", "",
             f"{described} {FIRST_ROW_WORDS[result.first_row]}; "
             "precision score = AUC of precision over centre error / GT diagonal in [0, 1] "
             "(see docs/evaluation.md).", ""]
    overall = {name: s.overall.scores() for name, s in result.trackers.items()}
    heading = "## Overall (Table I layout)" if protocol == "ope" else f"## Overall (Table I layout, {protocol.upper()})"
    parts += [heading, "", overall_table(overall, result.total_fps), ""]
    if protocol == "tre":
        one_pass = {name: s.overall_one_pass.scores() for name, s in result.trackers.items()}
        parts += ["## OPE (the runs from each sequence's first row)", "", overall_table(one_pass), ""]
    per = {name: ({q: c.scores() for q, c in s.sequences.items()}, overall[name])
           for name, s in result.trackers.items()}
    parts += ["## Per sequence (Table II layout)", "", per_sequence_table(per, sequence_names), ""]
    streamed = {name: s.overall_streaming.scores() for name, s in result.trackers.items() if s.streaming}
    if streamed:
        parts += ["## Offline vs streaming", "",
                  "| Tracker | Success score (offline) | Success score (streaming) | "
                  "Precision score (offline) | Precision score (streaming) |",
                  "|---|---|---|---|---|"]
        for name, s in streamed.items():
            o = overall[name]
            parts.append(f"| {name} | {o.success_score:.3f} | {s.success_score:.3f} | "
                         f"{o.precision_score:.3f} | {s.precision_score:.3f} |")
        parts.append("")
    if result.failures:
        parts += ["## Failed trackers", ""] + [f"- {n}: {m}" for n, m in result.failures.items()] + [""]
    return "\n".join(parts)


def write_markdown_report(result, path: str | Path, sequence_names: list[str]) -> None:
    atomic_write_text(path, experiment_markdown(result, sequence_names))
