#!/usr/bin/env bash
# Every CUDA path once, for a machine with a GPU (no GPU has run this project yet):
# each method on the quick benchmark with --device cuda in fp32 and in auto (bf16), and a
# few training steps of paper.yaml for stage 1, stage 2 and Atlas, with their throughput.
# Usage: OUT=/tmp/gpu-check bash scripts/gpu_check.sh   (logs and results under $OUT)
set -uo pipefail
OUT=${OUT:-/tmp/gpu-check}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
python3 -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.cuda.get_device_name())" || exit 1
status=0
for precision in fp32 auto; do
    python3 -m bench run --quick --device cuda --precision "$precision" --out "$OUT/quick-$precision" \
        --no-pictures 2>&1 | tee "$OUT/quick-$precision.log" || status=1
done
for method in volumefusion-stage1 volumefusion atlas; do
    python3 -m bench train --method "$method" --config volumefusion/paper.yaml --dataset synthetic-memory \
        --scenes 1 --max-frames 20 --max-steps 3 --device cuda --set "stage2.train_volume=[96,96,48]" \
        --out "$OUT/train-$method" 2>&1 | tee "$OUT/train-$method.log" || status=1
done
for method in volumefusion-stage1 volumefusion atlas; do
    python3 -m bench perf train --method "$method" --config volumefusion/paper.yaml --device cuda --steps 10 \
        --set "stage2.train_volume=[96,96,48]" --precision fp32,auto 2>&1 | tee "$OUT/perf-train-$method.log" || status=1
done
exit $status
