"""Simulated frames per second of the event simulator on a moving textured photo.

A scikit-image photo is translated by subpixel steps (natural content, moderate
event counts) at 240 fps timing, at 346x260 (DAVIS346) and 480x270 (the data's
downscaled videos). The upsampler's frames/s is printed too, for the same motion.

    python benchmarks/bench_simulator.py [--frames 480] [--compare-threads]

``--compare-threads`` instead times one thread against all numba threads at
346x260, alternating in one process, which is how ``PIXELS_PER_THREAD`` was chosen.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numba
import numpy as np
from skimage import data

from siamevent.simulator import EventSimulator, SimulatorConfig, esim, upsample_frames

FRAME_INTERVAL_US = 1_000_000 // 240


def moving_photo(width: int, height: int, num_frames: int, step_px: float = 0.35) -> list[np.ndarray]:
    """Frames of a photo panned diagonally by ``step_px`` per frame (linear interpolation)."""
    photo = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY)
    frames = []
    for k in range(num_frames):
        shift = k * step_px
        warp = np.float32([[1, 0, -shift], [0, 1, -0.6 * shift]])
        frames.append(cv2.warpAffine(photo, warp, (width, height), flags=cv2.INTER_LINEAR))
    return frames


def simulated_fps(frames: list[np.ndarray], config: SimulatorConfig) -> tuple[float, float, int]:
    """Frames per wall-clock second, frames per CPU second of this process, events."""
    height, width = frames[0].shape
    warmup = EventSimulator(width, height, config)
    for k in range(3):
        warmup.feed(frames[k], k * FRAME_INTERVAL_US)
    simulator = EventSimulator(width, height, config)
    num_events = 0
    start, start_cpu = time.perf_counter(), time.process_time()
    for k, frame in enumerate(frames):
        num_events += len(simulator.feed(frame, k * FRAME_INTERVAL_US))
    wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    return len(frames) / wall, len(frames) / cpu, num_events


def upsampled_fps(frames: list[np.ndarray], method: str) -> float:
    sparse = frames[::8][:16]
    stamps = [k * 8 * FRAME_INTERVAL_US for k in range(len(sparse))]
    start = time.perf_counter()
    count = sum(1 for _ in upsample_frames(sparse, stamps, target_fps=240.0, method=method))
    return count / (time.perf_counter() - start)


def compare_threads(repeats: int = 4, num_frames: int = 120) -> None:
    frames = moving_photo(346, 260, num_frames)
    most = numba.get_num_threads()
    # Lift the simulator's own threshold so that the kernels may use every thread.
    esim.PIXELS_PER_THREAD = 1
    results: dict[int, list[str]] = {1: [], most: []}
    for _ in range(repeats):
        for threads in results:
            numba.set_num_threads(threads)
            results[threads].append(f"{simulated_fps(frames, SimulatorConfig())[0]:.0f}")
    numba.set_num_threads(most)
    for threads, figures in results.items():
        print(f"simulate 346x260 ideal, {threads} thread(s): {', '.join(figures)} frames/s wall")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=480, help="frames simulated per size")
    parser.add_argument("--compare-threads", action="store_true",
                        help="time 1 thread against all numba threads instead")
    args = parser.parse_args()
    # The machine is shared: the load average says how far apart two runs' wall-clock figures
    # may lie; frames per CPU-second of this process move much less with the load.
    print(f"load average {os.getloadavg()[0]:.1f}, numba threads available {numba.get_num_threads()}")
    if args.compare_threads:
        compare_threads()
        return
    noisy = SimulatorConfig(threshold_sigma=0.03, refractory_us=100, shot_noise_rate_hz=0.1)
    for width, height in ((346, 260), (480, 270)):
        frames = moving_photo(width, height, args.frames)
        for name, config in (("ideal", SimulatorConfig()), ("noisy", noisy)):
            fps, cpu_fps, num_events = simulated_fps(frames, config)
            print(f"simulate {width}x{height} {name}: {fps:7.1f} frames/s wall, "
                  f"{cpu_fps:7.1f} frames per CPU-second ({num_events / len(frames):.0f} events/frame)")
        for method in ("dis", "farneback"):
            print(f"upsample {width}x{height} {method}: {upsampled_fps(frames, method):7.1f} frames/s out")


if __name__ == "__main__":
    main()
