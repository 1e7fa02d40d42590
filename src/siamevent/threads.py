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
