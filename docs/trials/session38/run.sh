#!/usr/bin/env bash
# Session 38: NBV with each five scans of a pose detected together (`detect.accumulate_scans` 5)
# and `map.min_observations` 2, ten scans a pose, seeds 7000 and 8000. Two lanes, one core each;
# about 45 minutes a lane on the 2-core AMD EPYC VM with the other lane beside it (longer beside
# a CI run). Run from the repo root with a release build at $BIN (default target/release/ff3d).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session38
acc() { "$BIN" trial --trials 30 --seed "$1" --scans-per-view 10 -p map.min_observations:=2 -p detect.accumulate_scans:=5 --planners nbv --json > "$OUT/nbv_s$1_acc5_mo2.json" 2> "/tmp/nbv_s$1_acc5_mo2.log"; }
acc 7000 &
acc 8000 &
wait
# Stopped early, their stderr kept (*_partial.log): ten scans per window (`accumulate_scans` 10,
# `min_observations` 2) on seed 7000 after 3 scenes, and the five-scan NBV on seed 9000
# (`--scans-per-view 5 -p map.min_observations:=3`) after 14 scenes.
