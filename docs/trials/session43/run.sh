#!/usr/bin/env bash
# Session 43 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). NBV, Table 2's protocol (ten scans a pose, threshold 5), with
# one detector pass a scan (`detect.grid_shifts` 1) instead of the default two: the two passes'
# fusion scores a box one pass alone found at half its score, so barely seen apples may fall
# under the score threshold more often with two. Scenes 7000-7029, two lanes, chunks of one
# seed range (trial k of --seed S is scene S+k-1); paired with session 35's default run.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session43
run() { # first-seed trials
  "$BIN" trial --trials "$2" --seed "$1" --scans-per-view 10 -p map.min_observations:=5 -p detect.grid_shifts:=1 --planners nbv --json \
    > "$OUT/nbv_s$1_scans10_gs1.json" 2> "$OUT/nbv_s$1_scans10_gs1.log"
}
lane() { # first seed, the chunk sizes
  local seed=$1; shift
  for n in "$@"; do run "$seed" "$n"; seed=$((seed + n)); done
}
lane 7000 8 7 &
lane 7015 8 7 &
wait
