#!/usr/bin/env bash
# Session 48 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). NBV, Table 2's protocol (ten scans a pose, threshold 5), with a
# detector trained from scratch for 12 epochs on arc and apple views with the hidden returns
# (`train --hidden-points`, commands in docs/trial-experiments.md "Session 48"), paired with
# session 35's run of the shipped detector (the same code for a simulated trial; sessions 46 and
# 47 reproduced it bit for bit). Scenes 7000-7029, two lanes of 15 (trial k of --seed S is scene
# S+k-1).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
W=${W:-runs/ff3d_hidden_fresh.safetensors}
TAG=${TAG:-hidden_fresh}
# EXTRA: more -p overrides, e.g. EXTRA="-p detect.score_threshold:=0.1" TAG=hidden_fresh_score010
EXTRA=${EXTRA:-}
OUT=docs/trials/session48
run() { # first seed
  "$BIN" trial --trials 15 --seed "$1" --scans-per-view 10 -p map.min_observations:=5 -p detect.weights:="$W" $EXTRA --planners nbv --json \
    > "$OUT/nbv_s$1_scans10_$TAG.json" 2> "$OUT/nbv_s$1_scans10_$TAG.log"
}
run "${S1:-7000}" &
run "${S2:-7015}" &
wait
