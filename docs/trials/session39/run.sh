#!/usr/bin/env bash
# Session 39: the five-scan NBV on seed 9000 with the current code (sessions 37 and 38 ran
# seeds 7000 and 8000), so the five-scan row pools 90 scenes like the ten-scan ones. About
# 30 min on the 2-core AMD EPYC VM beside builds and tests. Run from the repo root with a
# release build at $BIN (default target/release/ff3d).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session39
"$BIN" trial --trials 30 --seed 9000 --scans-per-view 5 -p map.min_observations:=3 --planners nbv --json > "$OUT/nbv_s9000_scans5.json" 2> /tmp/nbv_s9000_scans5.log
