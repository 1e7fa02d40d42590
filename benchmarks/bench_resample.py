"""Resampling: the figures docs/training.md quotes.

    python benchmarks/bench_resample.py
"""
import argparse
import time, numpy as np, cv2, torch
from siamevent.crops import crop_tensor
argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
torch.set_num_threads(2); cv2.setNumThreads(2)
def best(f, n=30):
    ts = []
    for _ in range(n):
        t = time.perf_counter(); f(); ts.append(time.perf_counter() - t)
    return min(ts) * 1e3
for g, out in ((60, 255), (150, 255), (60, 127)):
    grid = np.random.rand(18, g, g).astype(np.float32)
    cx, cy, r = g / 2 + 0.3, g / 2 - 0.2, g - 3.0
    s = r / out
    M = np.array([[s, 0, cx - r / 2 + 0.5 * s - 0.5], [0, s, cy - r / 2 + 0.5 * s - 0.5]])
    hwc = np.ascontiguousarray(np.moveaxis(grid, 0, -1))
    def warp():
        return np.concatenate([cv2.warpAffine(np.ascontiguousarray(hwc[..., c:c + 4]), M, (out, out),
                               flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT)
                               .reshape(out, out, -1) for c in range(0, 18, 4)], -1)
    exact = crop_tensor(grid, cx, cy, r, r, out)
    print(f"18x{g}x{g} -> {out}: grid_sample (crop_tensor) {best(lambda: crop_tensor(grid, cx, cy, r, r, out)):.2f} ms, "
          f"cv2.warpAffine x5 {best(warp):.2f} ms; max |cv2 - grid_sample| {np.abs(np.moveaxis(warp(), -1, 0) - exact).max():.4f}")
