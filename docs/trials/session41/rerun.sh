#!/usr/bin/env bash
# Session 42: session 41 was cut off during its random-view runs, so the chunks whose JSON it had
# not written are run again (the trials are seeded: scene 8008, which session 41 had logged, came
# out the same). Scenes 7008-7014 are cut 3 + 4 to even the two lanes.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session41
run() { # planner first-seed trials
  "$BIN" trial --trials "$3" --seed "$2" --scans-per-view 20 -p map.min_observations:=5 --planners "$1" --json \
    > "$OUT/$1_s$2_scans20_mo5.json" 2> "$OUT/$1_s$2_scans20_mo5.log"
}
{ run random 7000 8; run random 7008 3; } &
{ run random 8008 7; run random 7011 4; } &
wait
