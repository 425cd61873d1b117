#!/usr/bin/env bash
# Session 58's retrain (retrain.sh) went on from its committed checkpoint: the session ended
# before its 12 epochs (about 23 minutes an epoch on a 2-core machine). The training set is
# written again first where missing (the same command gives the same bytes; --resume checks its
# CRC-32), then the run resumes exactly (the optimiser's moments are beside the checkpoint) and the
# finished model is evaluated on the held-out scenes of today's pattern.
set -euo pipefail
B=${B:-target/release/ff3d}
C="-p colorize.depth_tolerance_m:=0.05"
L=docs/trials/session58
done_set() { grep -q '"complete": true' "$1/index.json" 2>/dev/null; }
done_set data/train900_p53 || $B dataset --seeds 0..300 --views 3 --out data/train900_p53 $C
done_set data/val_p53 || $B dataset --seeds 1000..1010 --views 3 --out data/val_p53 $C
done_set data/test_p53 || $B dataset --seeds 2000..2020 --views 3 --out data/test_p53 $C
mkdir -p runs
[ -f runs/ff3d_compact_p53.safetensors ] || cp $L/checkpoint/ff3d_compact_p53.safetensors $L/checkpoint/ff3d_compact_p53.optimizer.safetensors runs/
$B train --config compact --data data/train900_p53 --val data/val_p53 --centerness-target iou \
    --out runs/ff3d_compact_p53.safetensors --epochs 12 --seed 0 --resume 2>&1 | tee -a $L/train.log
$B eval --weights runs/ff3d_compact_p53.safetensors --data data/test_p53 --png $L/ff3d_compact_p53.pr.png --json > $L/heldout_p53_new.json
