#!/usr/bin/env bash
# Session 43 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). NBV, Table 2's protocol (ten scans a pose, threshold 5), with
# one detector pass a scan (`detect.grid_shifts` 1) instead of the default two, never measured
# in the trials: the second pass was chosen for held-out AP@0.5 (box quality), while the trials
# take their boxes only as the sphere fits' priors and count an apple found when five scans'
# detections join one map fruit. Scenes 7000-7029, two lanes, chunks of one seed range (trial k
# of --seed S is scene S+k-1); paired with session 35's default run (another machine).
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
# Then seed 8000 (started after 7000's 16 scenes came out +3.5 ± 2.2 points found).
lane 8000 8 7 &
lane 8015 8 7 &
wait
