"""Pair and step times: the figures docs/training.md quotes.

    python benchmarks/bench_pair_step.py fast
"""
import argparse
import time, torch
from siamevent.training.config import preset
from siamevent.training.pairs import PairSampler, collate_pairs
from siamevent.training.trainer import PairForward
from siamevent.training.losses import balanced_logistic_loss
from siamevent.models import SiamEventNet
torch.set_num_threads(2)
parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("preset", choices=("fast", "paper"), help="training preset to time")
name = parser.parse_args().preset
cfg = preset(name)
s = PairSampler(cfg)
t = time.perf_counter(); pairs = [s.pair(0, i) for i in range(16)]; tp = time.perf_counter() - t
print(f"{name}: 16 pairs (4 scenes, edge init) {tp:.2f} s -> {tp/16:.3f} s/pair; search events median",
      sorted(len(p.search) for p in pairs)[8], "grid", sorted(p.search.grid_width for p in pairs)[8])
cfg2 = cfg.with_overrides(["train.pairs.edge_init=false"])
s2 = PairSampler(cfg2)
t = time.perf_counter(); [s2.pair(0, i) for i in range(16)]; print(f"  without edge init {time.perf_counter()-t:.2f} s")
net = SiamEventNet(cfg.model); fwd = PairForward(net).train()
opt = torch.optim.SGD(net.parameters(), lr=1e-3, momentum=0.9)
batch = collate_pairs(pairs[:8])
for k in range(3):
    t = time.perf_counter()
    t0 = time.perf_counter()
    z = net.embed_crops(batch["template"], cfg.model.exemplar_size, batch["template_windows"])
    x = net.embed_crops(batch["search"], cfg.model.instance_size, batch["search_windows"])
    te = time.perf_counter() - t0
    loss = balanced_logistic_loss(net(z, x)); opt.zero_grad(); loss.backward(); opt.step()
    print(f"  step batch 8: {time.perf_counter()-t:.2f} s (embedding forward {te:.2f} s)")
