"""Thread counts of the libraries that parallelise inside one update: OpenCV, numba and torch.

Runtime setters only: changing ``NUMBA_NUM_THREADS`` in ``os.environ`` after numba
has started its threads makes its next compilation raise.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


def thread_counts() -> tuple[int, int, int]:
    """``(opencv, numba, torch)`` thread counts now in effect."""
    import cv2
    import numba
    import torch

    return cv2.getNumThreads(), numba.get_num_threads(), torch.get_num_threads()


def set_thread_counts(counts: tuple[int, int, int]) -> None:
    import cv2
    import numba
    import torch

    cv2.setNumThreads(counts[0])
    numba.set_num_threads(counts[1])
    torch.set_num_threads(counts[2])


def use_one_thread() -> None:
    """One thread per library, e.g. in each of several parallel worker processes."""
    set_thread_counts((1, 1, 1))


@contextmanager
def one_thread() -> Iterator[None]:
    """One thread per library inside the block; the previous counts are restored after it."""
    saved = thread_counts()
    use_one_thread()
    try:
        yield
    finally:
        set_thread_counts(saved)


def prefer_workqueue_threads() -> None:
    """Use numba's ``workqueue`` threading layer unless one is chosen (``NUMBA_THREADING_LAYER``) or running.

    With numba's default ``omp`` layer, its OpenMP team and torch's share libgomp,
    and for the first seconds after numba starts its threads each network update
    ran with a second native thread spinning beside it, several times slower
    (docs/performance.md, "Live tracking", has the benchmark runs before and after).
    The embedding runs on plain threads either way (``siamevent.representations.fast``),
    so the boxes do not change. Has no effect once numba's threads are running.

    Training needs it too: numba's ``omp`` layer terminates any process that forks after
    using it, and the data-loader workers of each epoch are forked after validation ran
    the tracker in the training process.
    """
    import os

    import numba

    if not os.environ.get("NUMBA_THREADING_LAYER"):
        numba.config.THREADING_LAYER = "workqueue"


def opencv_fork_safe() -> None:
    """Run OpenCV single-threaded in a process that forks workers (data loaders).

    OpenCV's thread pool is not fork-safe (opencv/opencv#5150, pytorch/pytorch#45198): a
    training run with procedural pairs hung at an epoch boundary, its forked worker waiting
    forever inside an OpenCV call on a condition variable of the parent's pool. With no pool
    in the parent, there is none to inherit.
    """
    import cv2

    cv2.setNumThreads(0)
