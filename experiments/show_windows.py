"""What the search branch sees: one GT row of a few sequences, as frame, window counts and leaky integration.

Per sequence (one row of the image), around the target's search region at GT row ``--row``:
the frame; the ``count1`` image of the GT interval before that row (the window a ``fast``
update sees, before its density cap); ``ON - OFF`` of the leaky integration (``decay2``) at
each ``--taus`` time constant, over a window of three of them. Counts are scaled by their
maximum, the leaky images by their 99th percentile of magnitude (grey is zero).

    python experiments/show_windows.py --data /work/out/train_sim --sequences otb_human9 dtb70_yacht2 \\
        uavdt_s1001 otb_carscale --out docs/img/session6_windows.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from siamevent.data.sequence import Sequence
from siamevent.geometry import search_region_size
from siamevent.representations import FastEmbedder

TILE = 160


def crop(image: np.ndarray, cx: float, cy: float, side: int) -> np.ndarray:
    padded = np.pad(image, side, mode="constant")
    x0, y0 = int(round(cx - side / 2)) + side, int(round(cy - side / 2)) + side
    return cv2.resize(padded[y0:y0 + side, x0:x0 + side], (TILE, TILE), interpolation=cv2.INTER_NEAREST)


def tiles(sequence: Sequence, row: int, taus_us: list[float]) -> np.ndarray:
    events = sequence.events()
    t = int(sequence.timestamps_us[row])
    x, y, w, h = (float(v) for v in sequence.groundtruth[row])
    side = int(max(search_region_size(w, h, 111, 223)))
    cx, cy = x + w / 2, y + h / 2
    frame = cv2.imread(str(sequence.frame_paths()[row]), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    out = [crop(frame, cx, cy, side)]
    window = events.slice_time_right_closed(int(sequence.timestamps_us[row - 1]), t).events
    counts = FastEmbedder("count1")(window["x"], window["y"], window["t"], window["p"],
                                    events.height, events.width)[0]
    counts = crop(counts, cx, cy, side)
    out.append(255.0 * counts / max(float(counts.max()), 1e-6))
    for tau in taus_us:
        window = events.slice_time_right_closed(int(t - 3 * tau), t).events
        leaky = FastEmbedder("decay2", decay_us=tau)(window["x"], window["y"], window["t"], window["p"],
                                                     events.height, events.width, t - 3 * tau, t)
        signed = crop(leaky[1] - leaky[0], cx, cy, side)
        scale = float(np.percentile(np.abs(signed), 99)) + 1e-6
        out.append(np.clip(128.0 + 127.0 * signed / scale, 0, 255))
    return np.hstack(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="folder of simulated sequence directories")
    parser.add_argument("--sequences", nargs="+", required=True)
    parser.add_argument("--row", type=int, default=30, help="GT row shown (at least 1)")
    parser.add_argument("--taus", nargs="+", type=float, default=[30_000.0, 100_000.0],
                        help="leaky-integration time constants, us")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = parser.parse_args()
    if args.row < 1:
        parser.error("--row must be at least 1: the count tile needs the GT interval before it")
    rows = []
    for name in args.sequences:
        sequence = Sequence(args.data / name)
        rows.append(tiles(sequence, min(args.row, len(sequence.timestamps_us) - 1), args.taus))
    image = np.vstack(rows).astype(np.uint8)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), image):
        raise SystemExit(f"{args.out}: could not write the image")
    print(f"{args.out}: {len(rows)} sequences x (frame, counts, " + ", ".join(f"decay {t / 1000:g} ms" for t in args.taus) + ")")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
