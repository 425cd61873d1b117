#!/usr/bin/env bash
# Session 55, the build of 3b3f73d (product code as 46c9cbe; the rosette [98.7025, -61]). Two lanes.
# refine.min_visible 0.15 (session 54 tried it on NBV 8000-8019) for the rest of the 60-scene
# headline: NBV 8020-8029, random 8000-8029, then NBV and random 7000-7029; each paired with
# the default runs of sessions 52-54 (ten scans a view, threshold 5). Chunks of five scenes so
# that a cut run leaves paired sets. Summarised by docs/trials/session55/summary.py.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session55
mv15() { "$BIN" trial --trials 5 --seed $2 --scans-per-view 10 -p map.min_observations:=5 -p refine.min_visible:=0.15 --planners $1 --json > $OUT/$1_s$2_scans10_min_visible15.json 2> $OUT/$1_s$2_scans10_min_visible15.log; }
# The issue's own command with every default (refine.min_visible 0.15 now), target/release/ff3d
# of 2956c8f: `run.sh default6`.
if [ "${1:-}" = default6 ]; then
  "$BIN" trial --trials 6 --apples 9 --views 3 --png $OUT/default6.png > $OUT/default6.txt 2> $OUT/default6.log
  exit
fi
# Then 7000-7029, each lane started when its first part ended: `run.sh seven A`, `run.sh seven B`.
if [ "${1:-}" = seven ]; then
  if [ "${2:-}" = A ]; then seeds="7000 7010 7020"; else seeds="7005 7015 7025"; fi
  for s in $seeds; do mv15 nbv $s; mv15 random $s; done
  exit
fi
( mv15 nbv 8020; for s in 8000 8010 8020; do mv15 random $s; done ) &
( mv15 nbv 8025; for s in 8005 8015 8025; do mv15 random $s; done ) &
wait
