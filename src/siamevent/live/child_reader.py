"""Read a live input in a child process, so that decoding it never competes with tracking for the GIL.

A DV network stream arrives in tens of thousands of small packets a second (a 2.1 M
events/s replay: 27 k packets/s of about 50 events). Decoding each packet is a short
burst of Python work; on a thread of the tracking process every burst takes the GIL,
and every torch or numba call of an update that released it must wait to take it back.
On this 2-core machine an update's p99 wall time was then 4–5× its CPU time, and 12–24 %
of the due updates were skipped (``benchmarks/bench_live.py``, whose runs compare both
readers; docs/performance.md, "Live tracking"). Here the source is opened and read
in a child process, which gathers the packets of a millisecond into one dv store before
decoding it (one decode instead of dozens: 17 us a packet before, 2.4 us after, on this
machine) and sends the tracking process that batch, stamped with the time the reader asked
for it (``time.monotonic``, one clock for the whole machine): the thread reader stamped a
batch once decoded, so later.

The child is forked where the platform can (so it inherits the parent's state, test
doubles included), else spawned. It ignores SIGINT (the parent handles Ctrl-C and stops
it), and it exits by itself when its parent is gone.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import sys
import time


from siamevent.events.container import EventStream
from siamevent.live import LiveStreamError

#: how long the child gathers packets into one batch (``DvInputSource.gather_s``)
BATCH_S = 0.001
#: how long the child sleeps when the source has nothing new
POLL_S = 0.001
#: the child's GIL switch interval (Python's default: 5 ms)
SWITCH_INTERVAL_S = 0.0002
#: how long :meth:`ChildReader.take` waits for more while what it took is older than the call
CATCH_UP_S = 0.002
#: how long the parent waits for the child to open the source
OPEN_TIMEOUT_S = 30.0


class EndOfStream:
    """The marker a reader queues after the last batch of a stream that ended (never instantiated)."""


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a :class:`LiveStreamError` with its message."""
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return LiveStreamError(str(exc) or type(exc).__name__)


def _read(spec: str, out: "multiprocessing.Queue", stop, parent_pid: int, relay_port: int | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    # The queue's feeder thread writes the batches to the pipe; with the default 5 ms switch
    # interval it waits that long for the GIL behind a busy reading loop, and batches pile up.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    from siamevent.live.sources import open_source

    try:
        source = open_source(spec, relay_port)
    except BaseException as exc:
        out.put(_portable(exc))
        return
    try:
        out.put(("ready", source.name, source.width, source.height))
        source.gather_s = BATCH_S
        while not stop.is_set():
            if os.getppid() != parent_pid:
                # nobody reads the queue any more (the child holds its read end too, so
                # writes would block at exit instead of failing): leave without flushing it
                out.cancel_join_thread()
                return
            # stamped as the reader asks: the packets of the batch arrived since the previous ask
            # (at most a poll interval before this stamp, more only while the reader was busy)
            # or arrive while it gathers (after the stamp)
            arrival = time.monotonic()
            batch = source.poll()
            if batch is not None:
                out.put((batch.events, arrival))
            elif source.is_running():
                stop.wait(POLL_S)
            else:
                # the stream closed; send what it had delivered before closing
                while (batch := source.poll()) is not None:
                    out.put((batch.events, time.monotonic()))
                out.put(EndOfStream)
                return
    except BaseException as exc:
        out.put(_portable(exc))
    finally:
        source.close()


class ChildReader:
    """A live input (``dv://HOST:PORT`` or ``camera[:SERIAL]``) read in a child process.

    ``name``, ``width`` and ``height`` come from the opened source, as with
    :class:`~siamevent.live.sources.EventSource`; opening errors are raised here, in the
    parent. Use as a context manager, then :meth:`take` as :class:`~siamevent.live.loop.BatchFeed`'s.
    """

    def __init__(self, spec: str):
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        # a dv:// stream is read through a StreamGuard of this process (the daemonic child may not
        # start processes); it holds the verdict on how the stream ended
        self._guard = self._open_guard(spec)
        self._queue = context.Queue()
        self._stop = context.Event()
        relay_port = self._guard.port if self._guard is not None else None
        self._process = context.Process(target=_read, args=(spec, self._queue, self._stop, os.getpid(), relay_port),
                                        name="siamevent-live-reader", daemon=True)
        self._process.start()
        first = self._get(OPEN_TIMEOUT_S, f"{spec}: the reader did not open the source within {OPEN_TIMEOUT_S:g} s")
        if isinstance(first, BaseException):
            error = self._problem() or first  # read before close(), which closes the guard
            self.close()
            raise error
        _, self.name, self.width, self.height = first
        self._ended = False

    @staticmethod
    def _open_guard(spec: str):
        from siamevent.live.sources import open_guard, parse_live_input

        parsed = parse_live_input(spec)
        return open_guard(parsed.host, parsed.port) if parsed.kind == "dv" else None

    def _problem(self) -> LiveStreamError | None:
        """The guard's reason the stream did not end cleanly, as an error to raise (None: it ended cleanly)."""
        problem = self._guard.problem() if self._guard is not None else None
        return LiveStreamError(problem) if problem else None

    def _get(self, timeout: float, message: str):
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            self.close()
            raise LiveStreamError(message) from None

    def take(self, wait_s: float) -> list:
        """Everything that has arrived: ``(EventStream, arrival)`` pairs and, at the end, :class:`EndOfStream`;
        waits up to ``wait_s`` for the first item. A reader that died raises :class:`LiveStreamError`."""
        started = time.monotonic()
        items = []
        try:
            items.append(self._queue.get(timeout=wait_s) if wait_s > 0 else self._queue.get_nowait())
            while True:
                # The pipe holds only 64 KB, so an empty pipe does not mean the child has nothing
                # more: while the batches are older than this call, wait briefly for the next.
                last = items[-1]
                stale = isinstance(last, tuple) and last[1] < started
                items.append(self._queue.get(timeout=CATCH_UP_S) if stale else self._queue.get_nowait())
        except queue.Empty:
            if not items and not self._ended and not self._process.is_alive() and self._queue.empty():
                raise LiveStreamError(f"the live reader process died (exit code {self._process.exitcode})") from None
        taken = []
        for item in items:
            if isinstance(item, BaseException):
                raise self._problem() or item
            if item is EndOfStream:
                self._ended = True
                if (problem := self._problem()) is not None:
                    raise problem
                taken.append(EndOfStream)
            else:
                events, arrival = item
                taken.append((EventStream(events, self.width, self.height), arrival))
        return taken

    def close(self) -> None:
        """Stop the child and wait for it (terminate it if it hangs)."""
        self._stop.set()
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout=5.0)
        self._queue.close()
        self._queue.cancel_join_thread()
        if self._guard is not None:
            self._guard.close()

    def __enter__(self) -> "ChildReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
