#!/usr/bin/env bash
# The generalisation table of docs/models.md (issue 22): every method with the shipped
# (synthetic-only) checkpoints, and vf-stage1-tsdf and volumefusion also with their synthetic
# + real variants (vf_stage1_mixed_cpu.pt, volumefusion_mixed_cpu.pt), on data none of them
# trained on; plus F-score against key-frame spacing on the same synthetic val rooms and
# camera paths.
#
#   bash scripts/generalisation.sh [OUT]            (default OUT: results/generalisation)
#
# REAL: the real validation block's root (default ../shared/data/7scenes-redkitchen, split
# redkitchen-val: frames 0-199 of redkitchen seq-01, held out from training). WIDE: the
# val rooms of synthetic/wide.yaml (other spacings, cameras, depth sensors, open-plan rooms;
# generated on first use). SPACING: a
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
MIXED=(--methods vf-stage1-tsdf,volumefusion
       --checkpoint "vf-stage1-tsdf=$CK/vf_stage1_mixed_cpu.pt,volumefusion=$CK/volumefusion_mixed_cpu.pt")
run() { python3 -m bench run --no-pictures --no-progress "$@"; }

[ -d "$SPACING/scans" ] || python3 -m bench synth --split val --scenes 2 --frames 160 \
    --set key_translation_m=0.05 --out "$SPACING"
[ -d "$SIZES/scans" ] || python3 -m bench synth --config synthetic/scannet-sizes.yaml --split test --out "$SIZES"

# 1. every method, and the real-data stage 1, on the kinds of unseen data
for data in test sizes wide real real-dense; do
    case $data in
        test) where=() ;;
        sizes) where=(--dataset synthetic --root "$SIZES" --split test) ;;
        wide) where=(--synthetic-config synthetic/wide.yaml --split val) ;;
        real) where=(--dataset 7scenes --root "$REAL" --split redkitchen-val) ;;
        real-dense) where=(--dataset 7scenes --root "$REAL" --split redkitchen-val --key-frames all --stride 10) ;;
    esac
    run "${where[@]}" --out "$OUT/$data/shipped"
    run "${where[@]}" "${MIXED[@]}" --out "$OUT/$data/mixed"
done

# 2. F-score against key-frame spacing, every method, the same rooms and camera paths
for spacing in 0.05 0.1 0.2 0.4; do
    run --dataset synthetic --root "$SPACING" --split val --key-frames "$spacing,15" --out "$OUT/spacing-$spacing/shipped"
    run --dataset synthetic --root "$SPACING" --split val --key-frames "$spacing,15" "${MIXED[@]}" \
        --out "$OUT/spacing-$spacing/mixed"
done
