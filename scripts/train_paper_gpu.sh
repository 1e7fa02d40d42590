#!/usr/bin/env bash
# Train the `paper` preset (AlexNet-BN on 18-channel EST, 127/255 crops, 50 epochs)
# in about ten minutes on one GPU; the same command runs (slowly) on the CPU.
#
#   scripts/train_paper_gpu.sh [OUT_DIR] [extra `siamevent train` arguments...]
#
# Environment knobs:
#   EPOCH_SIZE   pairs per epoch (default 640: 50 x 640 = 32k pairs). On a GPU the
#                step is bound by rendering procedural scenes on the CPU workers, so
#                size it to the CPU: each worker renders ~5 pairs/s (docs/training.md).
#   NUM_WORKERS  data-loader workers (default: CPU cores - 2, at least 1)
#   DATA         a dataset directory of sequence dirs to train on instead of
#                procedural scenes (much cheaper per pair than rendering)
#   NPROC        processes for torchrun DDP (default 1; one per GPU)
# Resume after an interruption by running the same command again: it continues
# from OUT_DIR/last.pt exactly where it stopped.
set -euo pipefail

OUT_DIR="${1:-runs/paper_gpu}"
shift || true
EPOCH_SIZE="${EPOCH_SIZE:-640}"
CORES="$(nproc)"
NUM_WORKERS="${NUM_WORKERS:-$(( CORES > 3 ? CORES - 2 : 1 ))}"
NPROC="${NPROC:-1}"

if python -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)"; then
    echo "CUDA found: training on the GPU with ${NUM_WORKERS} data workers" >&2
else
    echo "no CUDA GPU: training on the CPU (this takes hours, not minutes)" >&2
fi

ARGS=(--config paper --out "$OUT_DIR" --epoch-size "$EPOCH_SIZE"
      --set train.num_workers="$NUM_WORKERS" --set train.device=auto
      --set train.checkpoint_every_steps=100)
if [[ -n "${DATA:-}" ]]; then
    ARGS+=(--data "$DATA")
fi
if [[ -f "$OUT_DIR/last.pt" ]]; then
    ARGS+=(--resume)
fi

if [[ "$NPROC" -gt 1 ]]; then
    exec python -m torch.distributed.run --standalone --nproc_per_node "$NPROC" \
        -m siamevent.cli train "${ARGS[@]}" "$@"
fi
exec python -m siamevent.cli train "${ARGS[@]}" "$@"
