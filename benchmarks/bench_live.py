"""Live tracking latency: a dense recording served by ``siamevent replay``, tracked through ``dv://``.

By default the recording is the shared video ``otb_crossing`` turned into events
(``out/shared_sim/otb_crossing`` when that simulated dataset exists, else
``siamevent simulate`` into the work folder), written to AEDAT 4 with dv-processing,
so the server reads a camera-format file. For each speed it starts ``siamevent
replay --speed S`` on a free loopback port and runs the live loop
(``siamevent.live.loop.track_live``) with the shipped ``fast`` weights, then prints

* ``updates`` processed and ``skipped`` (due updates passed over because the tracker was behind), and their fraction;
* latency p50 / p99 / max: wall time from an update's due time (arrival of the batch that completes its window) to its box being written;
* ``fps``: processed updates per wall second; ``compute fps``: per second of update compute;
* update p99 wall / cpu: an update's wall time against its thread's CPU time (a wide gap: waiting for a core);
* the replay server's send lag p99 (how late it sent events against their schedule);
* CPU seconds of the three processes over the run (the server, the child reader, the tracking
  process, all threads of each) against its wall time: on two cores they compete for CPU. (The
  server is siamevent's own socket server, ``siamevent.live.server``; dv-processing's
  ``NetworkWriter`` kept a core busy at any event rate.)

Each speed runs once per ``--readers`` entry: the input read in a child process (``process``, the
default of ``siamevent track dv://...``) and on a thread of the tracking process (``thread``), back
to back with the same tracker, so the two can be compared within one run.

The init box is the sequence's first GT row, used at the first event; the figures are about speed, not accuracy.

    python benchmarks/bench_live.py [--speeds 1 4] [--every-ms 40] [--threads 1] [--backend torch|onnx] [--work $OUT/bench_live]
    python benchmarks/bench_live.py --recording REC.aedat4 --init x,y,w,h
    python benchmarks/bench_live.py --recording SEQ/events.h5 --init x,y,w,h --aedat4

``--aedat4`` first writes a recording of another format to AEDAT 4 in the work folder, as
the default does, so the server reads a camera-format file as a DV user replaying a
camera recording would.
"""

from __future__ import annotations

import argparse
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("SIAMEVENT_DATA", REPO.parent / "shared" / "data"))
DEFAULT_VIDEO = SHARED / "frames" / "otb_crossing"
SIMULATED = REPO / "out" / "shared_sim" / "otb_crossing"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def simulated_sequence(work: Path) -> Path:
    from siamevent.data.sequence import is_sequence_dir

    if SIMULATED.is_dir() and is_sequence_dir(SIMULATED):
        return SIMULATED
    out = work / "otb_crossing"
    if not (out.is_dir() and is_sequence_dir(out)):
        subprocess.run([sys.executable, "-m", "siamevent.cli", "simulate", str(DEFAULT_VIDEO), "--out", str(out)],
                       check=True)
    return out


def cpu_seconds(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def write_aedat4(stream, path: Path) -> None:
    """``stream`` as an AEDAT 4 file written by dv-processing (events only)."""
    import dv_processing as dv

    from siamevent.live.sources import events_to_dv

    config = dv.io.MonoCameraWriter.EventOnlyConfig("siamevent-bench", (stream.width, stream.height))
    writer = dv.io.MonoCameraWriter(str(path), config)
    for start in range(0, len(stream), 100_000):
        writer.writeEvents(events_to_dv(stream.events[start:start + 100_000]))
    del writer  # closes the file


def replay(path: Path, port: int, speed: float) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "siamevent.cli", "replay", str(path), "--port", str(port),
                             "--speed", str(speed), "--json"], stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "waiting for a client" not in line:
        proc.kill()
        raise SystemExit(f"replay did not start: {line!r}")
    return proc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recording", default=None, help="event file to replay (default: simulated otb_crossing)")
    parser.add_argument("--init", default=None, metavar="x,y,w,h", help="init box (needed with --recording)")
    parser.add_argument("--speeds", nargs="+", type=float, default=[1.0, 4.0])
    parser.add_argument("--every-ms", type=float, default=40.0, help="update interval on the stream clock (default 40)")
    parser.add_argument("--threads", type=int, default=1, help="network threads for the tracker, torch or onnxruntime (default 1)")
    parser.add_argument("--aedat4", action="store_true", help="write --recording to AEDAT 4 first")
    parser.add_argument("--backend", choices=["torch", "onnx"], default="torch",
                        help="the tracker's network backend (default torch; onnx: onnxruntime, about half the CPU)")
    parser.add_argument("--readers", nargs="+", choices=["process", "thread"], default=["process", "thread"],
                        help="where the live input is read, each run in turn per speed (default: both, an A/B)")
    parser.add_argument("--work", default=None, help="folder for the simulated sequence and the AEDAT 4 file")
    args = parser.parse_args()

    import json

    from siamevent.data.sequence import Sequence
    from siamevent.events.io import read_events
    from siamevent.live.loop import track_live
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_live_"))
    work.mkdir(parents=True, exist_ok=True)
    if args.recording is None:
        sequence = Sequence(simulated_sequence(work))
        stream = sequence.events()
        init = tuple(float(v) for v in sequence.init_box)
        recording = work / "otb_crossing.aedat4"
        write_aedat4(stream, recording)
        if not (read_events(recording).events == stream.events).all():
            raise SystemExit(f"{recording}: does not read back as the sequence's events")
        origin = f"{sequence.path} -> {recording}"
    else:
        if args.init is None:
            raise SystemExit("--recording needs --init x,y,w,h")
        recording = Path(args.recording)
        stream = read_events(recording)
        init = tuple(float(v) for v in args.init.split(","))
        origin = str(recording)
        if args.aedat4 and recording.suffix.lower() != ".aedat4":
            recording = work / f"{Path(args.recording).parent.name or 'recording'}.aedat4"
            write_aedat4(stream, recording)
            if not (read_events(recording).events == stream.events).all():
                raise SystemExit(f"{recording}: does not read back as the recording's events")
            origin = f"{origin} -> {recording}"
    duration_s = (stream.t_last - stream.t_first) / 1e6
    print(f"recording {origin}: {len(stream)} events, {stream.width}x{stream.height}, {duration_s:.2f} s, "
          f"{len(stream) / duration_s / 1e6:.3f} M ev/s; init {init}; every {args.every_ms:g} ms; "
          f"fast preset, {args.backend} backend, {args.threads} thread(s); load average {os.getloadavg()[0]:.2f}")

    tracker = SiamEventTracker.from_pretrained("fast", num_threads=args.threads, backend=args.backend)
    for speed, reader in [(speed, reader) for speed in args.speeds for reader in args.readers]:
        port = free_port()
        server = replay(recording, port, speed)
        children_before, own_before, wall_before = cpu_seconds(resource.RUSAGE_CHILDREN), \
            cpu_seconds(resource.RUSAGE_SELF), time.monotonic()
        summary = track_live(f"dv://127.0.0.1:{port}", work / f"live_{speed:g}x_{reader}.txt", init_box=init,
                             every_ms=args.every_ms, tracker=tracker, reader=reader)
        tracker_cpu, wall = cpu_seconds(resource.RUSAGE_SELF) - own_before, time.monotonic() - wall_before
        served, _ = server.communicate(timeout=60)
        served = json.loads(served.strip().splitlines()[-1])
        lag = served["send_lag_p99_ms"]
        # the server and a child reader are both children of this process, waited for by now
        reader_cpu = cpu_seconds(resource.RUSAGE_CHILDREN) - children_before - served["cpu_s"]
        print(f"  {speed:g}x, {reader} reader: {summary['updates']} updates, {summary['skipped']} skipped "
              f"({summary['skipped_fraction']:.3f}), latency p50 {summary['latency_p50_ms']} ms / "
              f"p99 {summary['latency_p99_ms']} ms / max {summary['latency_max_ms']} ms, {summary['fps']} fps "
              f"(compute {summary['compute_fps']} fps), update p99 wall {summary['update_wall_p99_ms']} ms / "
              f"cpu {summary['update_cpu_p99_ms']} ms, edge-detector pauses {summary['paused']}, "
              f"buffer peak {summary['buffer_peak_events']} events; replay send lag p99 {lag} ms "
              f"({served['packets']} packets); CPU s over {wall:.1f} s wall: server {served['cpu_s']:.1f}, "
              f"reader {reader_cpu:.1f}{' (a thread of the tracker)' if reader == 'thread' else ''}, "
              f"tracker {tracker_cpu:.1f}; load average {os.getloadavg()[0]:.2f}")
        time.sleep(0.5)


if __name__ == "__main__":
    main()
