#!/usr/bin/env bash
# Session 47 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). NBV, Table 2's protocol (ten scans a pose, threshold 5), with a
# detector fine-tuned from the shipped one on arc and apple views with the hidden returns
# (`train --hidden-points`, commands in docs/trial-experiments.md "Session 47"), paired with
# session 35's run of the shipped detector (the same code for a simulated trial; session 46
# reproduced it bit for bit). Scenes 7000-7029, two lanes of 15 (trial k of --seed S is scene S+k-1).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
W=${W:-runs/ff3d_hidden_apple.safetensors}
TAG=${TAG:-hidden_apple}
# EXTRA: more -p overrides, e.g. EXTRA="-p detect.score_threshold:=0.1" TAG=hidden_apple_score010
EXTRA=${EXTRA:-}
OUT=${OUT:-docs/trials/session47}
run() { # first seed
  "$BIN" trial --trials 15 --seed "$1" --scans-per-view 10 -p map.min_observations:=5 -p detect.weights:="$W" $EXTRA --planners nbv --json \
    > "$OUT/nbv_s$1_scans10_$TAG.json" 2> "$OUT/nbv_s$1_scans10_$TAG.log"
}
run "${S1:-7000}" &
run "${S2:-7015}" &
wait
