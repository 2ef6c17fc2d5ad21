#!/usr/bin/env bash
# The generalisation table of docs/models.md (issue 22): every method, and each learned one
# with its synthetic-only and its synthetic + real checkpoints, on data none of them trained
# on, plus F-score against key-frame spacing on the same synthetic val rooms.
#
#   bash scripts/generalisation.sh [OUT]            (default OUT: results/generalisation)
#
# REAL: the real validation block's root (default ../shared/data/7scenes-redkitchen, split
# redkitchen-val: frames 0-199 of redkitchen seq-01, held out from training). SPACING: a
# root of synthetic val rooms written densely (key frames 0.05 m apart; made below when
# absent) from which --key-frames takes 0.05 / 0.1 / 0.2 / 0.4 m. SIZES: a root of the
# ScanNet-size profile (synthetic/scannet-sizes.yaml; made below when absent). Every run
# is cached under its own OUT folder, so a rerun only computes what changed.
set -euo pipefail
OUT=${1:-results/generalisation}
REAL=${REAL:-../shared/data/7scenes-redkitchen}
SPACING=${SPACING:-$OUT/data/spacing-val}
SIZES=${SIZES:-$OUT/data/scannet-sizes}
CK=methods/checkpoints
SYNTHETIC_ONLY="vf-stage1-tsdf=$CK/vf_stage1_synthetic_cpu.pt,volumefusion=$CK/volumefusion_synthetic_cpu.pt,atlas=$CK/atlas_synthetic_cpu.pt"
LEARNED=vf-stage1-tsdf,volumefusion,atlas
run() { python3 -m bench run --no-pictures --no-progress "$@"; }

[ -d "$SPACING/scans" ] || python3 -m bench synth --split val --scenes 3 --frames 160 \
    --set key_translation_m=0.05 --out "$SPACING"
[ -d "$SIZES/scans" ] || python3 -m bench synth --config synthetic/scannet-sizes.yaml --split test --out "$SIZES"

# 1. each learned model, both training sets, on the three kinds of unseen data
for data in test sizes real; do
    case $data in
        test) where=() ;;
        sizes) where=(--dataset synthetic --root "$SIZES" --split test) ;;
        real) where=(--dataset 7scenes --root "$REAL" --split redkitchen-val) ;;
    esac
    run "${where[@]}" --out "$OUT/$data/synthetic+real"
    run "${where[@]}" --methods "$LEARNED" --checkpoint "$SYNTHETIC_ONLY" --out "$OUT/$data/synthetic-only"
done

# 2. F-score against key-frame spacing, every method, the same rooms and camera paths
for spacing in 0.05 0.1 0.2 0.4; do
    run --dataset synthetic --root "$SPACING" --split val --key-frames "$spacing,15" --out "$OUT/spacing-$spacing"
done
