"""One dataset folder out of several simulations of the same videos (symbolic links, no copies).

Each simulated set (``siamevent simulate DIR --out SET --threshold C ...``) holds one
realisation of every video. The combined folder links the sequences of a split from every
set, named ``<name>`` for the first set and ``<name>@<tag>`` for the others, and writes a
``splits.json`` whose split lists all of them. Training on it draws a realisation at random
with each pair; validation keeps to the first set's own split.

    python experiments/combine_datasets.py --out $OUT/train_mix \\
        $OUT/train_sim c10=$OUT/train_sim_c10 c22=$OUT/train_sim_c22
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from siamevent.data.sequence import Dataset
from siamevent.io_utils import atomic_write_text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("first", help="the first set (its sequences keep their names, and its splits.json is read)")
    parser.add_argument("others", nargs="*", metavar="TAG=DIR", help="further sets, each with a tag for its names")
    parser.add_argument("--split", default="train", help="split to combine (default train)")
    parser.add_argument("--out", required=True, help="the combined folder to write (must not exist)")
    args = parser.parse_args()
    out = Path(args.out)
    if out.exists():
        parser.error(f"{out} exists; choose a new folder")
    sets = [("", Path(args.first))]
    for item in args.others:
        tag, sep, path = item.partition("=")
        if not sep or not tag:
            parser.error(f"{item!r}: expected TAG=DIR")
        sets.append((tag, Path(path)))
    names = Dataset(sets[0][1], split=args.split).names
    out.mkdir(parents=True)
    combined = []
    for tag, root in sets:
        available = set(Dataset(root).names)
        missing = sorted(set(names) - available)
        if missing:
            parser.error(f"{root}: lacks {', '.join(missing[:5])}; simulate them first")
        for name in names:
            link = f"{name}@{tag}" if tag else name
            os.symlink((root / name).resolve(), out / link)
            combined.append(link)
    atomic_write_text(out / "splits.json", json.dumps({args.split: combined}, indent=1) + "\n")
    print(f"{out}: {len(combined)} sequences ({len(names)} videos x {len(sets)} sets) in split {args.split!r}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
