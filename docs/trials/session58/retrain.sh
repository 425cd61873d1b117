#!/bin/bash
# The shipped detector's recipe (README, "Training and accuracy") on today's simulator: the
# same seeds, colouring (0.05) and training command; only the Lidar's rosette is today's
# default (session 53) instead of `docs/trials/session53/rosette_before53.json`.
set -euo pipefail
B=${B:-target/release/ff3d}
C="-p colorize.depth_tolerance_m:=0.05"
L=docs/trials/session58
$B dataset --seeds 0..300 --views 3 --out data/train900_p53 $C
$B dataset --seeds 1000..1010 --views 3 --out data/val_p53 $C
$B dataset --seeds 2000..2020 --views 3 --out data/test_p53 $C
mkdir -p runs
$B train --config compact --data data/train900_p53 --val data/val_p53 \
    --centerness-target iou --out runs/ff3d_compact_p53.safetensors --epochs 12 --seed 0 2>&1 | tee $L/train.log
$B eval --weights runs/ff3d_compact_p53.safetensors --data data/test_p53 --png $L/ff3d_compact_p53.pr.png --json > $L/heldout_p53_new.json
$B eval --weights models/ff3d_compact.safetensors --data data/test_p53 --json > $L/heldout_p53_shipped.json
