"""Forward and embedding times: the figures docs/training.md quotes.

    python benchmarks/bench_forward.py
"""
import argparse
import time, numpy as np, torch
from siamevent.training.config import preset
from siamevent.models import SiamEventNet
from siamevent.crops import embed_region
from siamevent.events import EventStream
from siamevent.representations import FastEmbedder
argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
torch.set_num_threads(2)
def best(f, n=20):
    f(); ts = []
    for _ in range(n):
        t = time.perf_counter(); f(); ts.append(time.perf_counter() - t)
    return min(ts) * 1e3
for name in ("paper", "fast"):
    m = preset(name).model
    net = SiamEventNet(m).eval()
    z = torch.randn(1, net.in_channels, m.exemplar_size, m.exemplar_size)
    with torch.inference_mode():
        zf = net.features(z)
        res = {k: best(lambda: net.correlate(zf, net.features(torch.randn(k, net.in_channels, m.instance_size, m.instance_size))))
               for k in (1, 3)}
        tz = best(lambda: net.features(z))
    print(f"{name} ({m.representation}, {net.in_channels} ch) {m.exemplar_size}/{m.instance_size} width {m.width_mult}: template {tz:.1f} ms, "
          f"search+xcorr 1 scale {res[1]:.1f} ms, 3 scales {res[3]:.1f} ms")
rng = np.random.default_rng(0); n = 200_000
stream = EventStream.from_arrays(rng.integers(0, 240, n), rng.integers(0, 180, n), np.sort(rng.integers(0, 100_000, n)), rng.integers(0, 2, n), 240, 180)
est = FastEmbedder.from_name("est")
for out, rw in ((223, 120.0), (255, 120.0)):
    ms = best(lambda: embed_region(est, stream, 120.0, 90.0, rw, rw, out, 80_000, 100_000))
    k = int(((stream.t >= 80_000) & (np.abs(stream.x.astype(int) - 120) < 61) & (np.abs(stream.y.astype(int) - 90) < 61)).sum())
    print(f"embed_region EST 18ch, {rw:.0f}x{rw:.0f} px region (~{k} events) -> {out}: {ms:.1f} ms")
