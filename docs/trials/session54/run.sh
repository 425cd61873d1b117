#!/usr/bin/env bash
# Session 54, the build of 46c9cbe (every default; the rosette [98.7025, -61]). Two lanes.
# First, NBV with ten scans a view on seeds 8000-8009 at the default refine.min_visible (0.3)
# and at 0.15 (lower: more fits trusted):
#   nbv_s8000_scans10.json, nbv_s8000_scans10_min_visible15.json
# Then the rest of seeds 8000-8029 for NBV and random, in chunks of five scenes so that a cut
# run leaves paired sets. Summarised by docs/trials/session54/summary.py.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session54
ten() { "$BIN" trial --trials ${4:-5} --seed $2 --scans-per-view 10 -p map.min_observations:=5 ${3:-} --planners $1 --json > $OUT/$1_s$2_scans10${5:-}.json 2> $OUT/$1_s$2_scans10${5:-}.log; }
if [ "${1:-}" = first ]; then
  ( ten nbv 8000 "" 10 "" ) &
  ( ten nbv 8000 "-p refine.min_visible:=0.15" 10 _min_visible15 ) &
  wait
  exit
fi
if [ "${1:-}" = more ]; then   # run beside CI, one lane, after the rest
  for s in 8010 8015; do ten nbv $s "-p refine.min_visible:=0.15" 5 _min_visible15; done
  exit
fi
( for s in 8000 8005; do ten random $s; done; ten nbv 8010; ten random 8010; ten nbv 8020 ) &
( ten nbv 8015; ten random 8015; ten nbv 8025; ten random 8025; ten random 8020 ) &
wait
