#!/usr/bin/env bash
# Session 39: the five-scan NBV on seed 9000 with the current code (sessions 37 and 38 ran
# seeds 7000 and 8000), so the five-scan row pools 90 scenes like the ten-scan ones. About
# 30 min on the 2-core AMD EPYC VM beside builds and tests. Run from the repo root with a
# release build at $BIN (default target/release/ff3d).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session39
"$BIN" trial --trials 30 --seed 9000 --scans-per-view 5 -p map.min_observations:=3 --planners nbv --json > "$OUT/nbv_s9000_scans5.json" 2> /tmp/nbv_s9000_scans5.log
# Then NBV with each pose's ten scans detected together, a fruit reported once two of the three
# windows detected it; seeds 7000 and 8000 in two lanes (65 and 28 min here, the first beside CI).
acc10() { "$BIN" trial --trials 30 --seed "$1" --scans-per-view 10 -p map.min_observations:=2 -p detect.accumulate_scans:=10 --planners nbv --json > "$OUT/nbv_s$1_acc10_mo2.json" 2> "/tmp/nbv_s$1_acc10_mo2.log"; }
acc10 7000 &
acc10 8000 &
wait
# Last, session 38's five-scan windows (threshold 2) on seed 9000, in two lanes of 15 scenes
# (14 min each here).
acc5() { "$BIN" trial --trials 15 --seed "$1" --scans-per-view 10 -p map.min_observations:=2 -p detect.accumulate_scans:=5 --planners nbv --json > "$OUT/nbv_s$1_acc5_mo2.json" 2> "/tmp/nbv_s$1_acc5_mo2.log"; }
acc5 9000 &
acc5 9015 &
wait
# Stopped for time after 24 of 30 scenes (stderr in nbv_s9000_mo3_partial.log; compare with
# python3 docs/trials/session39/partial_mo3.py): threshold 3, every scan alone, seed 9000.
mo3() { "$BIN" trial --trials 15 --seed "$1" --scans-per-view 10 -p map.min_observations:=3 --planners nbv --json > "$OUT/nbv_s$1_mo3.json" 2> "/tmp/nbv_s$1_mo3.log"; }
mo3 9000 &
mo3 9015 &
wait
