#!/usr/bin/env bash
# Session 40 (fresh 2-core machine, no GPU). Run from the repo root with a release build at
# $BIN (default target/release/ff3d); each part is two lanes of 15 scenes.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session40
# Threshold 3 on seed 9000 (session 39 stopped after 24 of its 30 scenes), every scan alone,
# ten scans a pose: completes Table 2's threshold-3 row to 90 scenes, and checks this machine
# against session 39's stderr (docs/trials/session39/nbv_s9000_mo3_partial.log).
mo3() { "$BIN" trial --trials 15 --seed "$1" --scans-per-view 10 -p map.min_observations:=3 --planners nbv --json > "$OUT/nbv_s$1_mo3.json" 2> "$OUT/nbv_s$1_mo3.log"; }
mo3 9000 &
mo3 9015 &
wait
# Twenty scans a pose (2 s at 10 Hz), threshold 5, every scan alone: does a longer dwell find
# the apples ten scans detect too rarely? Scenes 7000-7014 and 8000-8014, paired with
# session 35's ten-scan runs of the same scenes.
scans20() { "$BIN" trial --trials 15 --seed "$1" --scans-per-view 20 -p map.min_observations:=5 --planners nbv --json > "$OUT/nbv_s$1_scans20_mo5.json" 2> "$OUT/nbv_s$1_scans20_mo5.log"; }
scans20 7000 &
scans20 8000 &
wait
# Started at the end of the session to get the next 12 scenes: 7015-7020 and 8015-8020.
more20() { "$BIN" trial --trials 6 --seed "$1" --scans-per-view 20 -p map.min_observations:=5 --planners nbv --json > "$OUT/nbv_s$1_scans20_mo5.json" 2> "$OUT/nbv_s$1_scans20_mo5.log"; }
more20 7015 &
more20 8015 &
wait
