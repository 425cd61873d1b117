#!/usr/bin/env bash
# Session 57, the build of 483d4d5 (product code as 22acfad; the trials' code as 2956c8f).
# The last ten fresh scenes, 9020-9029, at every default of the headline (ten scans a view,
# threshold 5, refine.min_visible 0.15), NBV and the random view: the same command as
# session 56's `run.sh nine`. Two lanes of five scenes: `run.sh A`, `run.sh B`.
# Summarised by docs/trials/session56/summary.py (it globs session57 too).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session57
mv15() { "$BIN" trial --trials 5 --seed $2 --scans-per-view 10 -p map.min_observations:=5 -p refine.min_visible:=0.15 --planners $1 --json > $OUT/$1_s$2_scans10_min_visible15.json 2> $OUT/$1_s$2_scans10_min_visible15.log; }
if [ "${1:-}" = A ]; then s=9020; else s=9025; fi
mv15 nbv $s
mv15 random $s
