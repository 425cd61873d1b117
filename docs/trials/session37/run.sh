#!/usr/bin/env bash
# Session 37: Table 2's rows still on session 33's build (d0b4d8f) rerun with the current code
# (fa7de41; default parameters, no crop box). Two lanes, one core each. Run from the repo root
# with a release build copied to $BIN (default target/release/ff3d); progress goes to /tmp/*.log.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session37
five() { "$BIN" trial --trials 30 --seed "$2" --scans-per-view 5 -p map.min_observations:=3 --planners "$1" --json > "$OUT/$1_s$2_scans5.json" 2> "/tmp/$1_s$2_scans5.log"; }
ten() { "$BIN" trial --trials 30 --seed "$2" --scans-per-view 10 -p map.min_observations:=5 --planners "$1" --json > "$OUT/$1_s$2_scans10.json" 2> "/tmp/$1_s$2_scans10.log"; }
# What ran (the five-scan NBV on seed 9000 and the five-scan sweep were left out for time: a
# five-scan run took about 40 minutes here, an hour beside a CI run):
( five nbv 7000; five nbv 8000 ) &
( ten sweep 8000 ) &
wait
# Not run: five nbv 9000; five sweep 7000; five sweep 8000
