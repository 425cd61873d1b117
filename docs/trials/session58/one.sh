#!/usr/bin/env bash
# Session 58: the paper's protocol (one scan a pose, threshold 1, every default but the
# detector) on the 90 scenes of sessions 56-57 (seeds 7000-7029, 8000-8029, 9000-9029), NBV
# with the detector retrained on today's Lidar pattern (`retrain.sh`), paired with the
# shipped detector's runs of sessions 56 and 57. Two lanes: `one.sh A`, `one.sh B` (the 9000
# block split between them: 9000-9014, 9015-9029).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
W=${W:-runs/ff3d_compact_p53.safetensors}
OUT=docs/trials/session58
one() { "$BIN" trial --trials $3 --seed $2 --planners $1 -p detect.weights:=$W --json > $OUT/$1_s$2_scans1_p53.json 2> $OUT/$1_s$2_scans1_p53.log; }
if [ "${1:-}" = A ]; then
  one nbv 7000 30; one nbv 9000 15
else
  one nbv 8000 30; one nbv 9015 15
fi
