#!/usr/bin/env bash
# Session 59: the random-view baseline of the paper's protocol (one scan a pose, threshold 1,
# every default but the detector) with the detector retrained on today's Lidar pattern
# (session 58's retrain.sh / resume.sh), on the 90 scenes its NBV ran on
# (`session58/one.sh`). Two lanes: `random.sh A`, `random.sh B`.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
W=${W:-runs/ff3d_compact_p53.safetensors}
OUT=docs/trials/session59
one() { "$BIN" trial --trials $3 --seed $2 --planners $1 -p detect.weights:=$W --json > $OUT/$1_s$2_scans1_p53.json 2> $OUT/$1_s$2_scans1_p53.log; }
if [ "${1:-}" = A ]; then
  one random 7000 30; one random 9000 15
else
  one random 8000 30; one random 9015 15
fi
