#!/usr/bin/env bash
# Session 56, the build of 783a4ff (product code as 2956c8f: refine.min_visible 0.15 by default).
# The last ten scenes of the 60-scene headline at 0.15: NBV and the random view on 7020-7029,
# ten scans a view, threshold 5, the same command as session 55's run.sh (the 0.15 is explicit
# though it is the default now, so the files match session 55's). Two lanes of five scenes.
# Summarised by docs/trials/session55/summary.py (60 scenes with these).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session56
mv15() { "$BIN" trial --trials 5 --seed $2 --scans-per-view 10 -p map.min_observations:=5 -p refine.min_visible:=0.15 --planners $1 --json > $OUT/$1_s$2_scans10_min_visible15.json 2> $OUT/$1_s$2_scans10_min_visible15.log; }
# The paper's protocol (one scan a pose, threshold 1) at every default, the one-scan rows of
# Table 2 (session 52's NBV and session 53's random and sweep commands): `run.sh one`, beside.
if [ "${1:-}" = one ]; then
  "$BIN" trial --trials 30 --seed 7000 --planners nbv --json > $OUT/nbv_s7000_scans1.json 2> $OUT/nbv_s7000_scans1.log
  "$BIN" trial --trials 30 --seed 7000 --planners random,sweep --json > $OUT/random_sweep_s7000_scans1.json 2> $OUT/random_sweep_s7000_scans1.log
  exit
fi
# Fresh scenes 9000-9029 (never run on the new scan pattern; 0.15 was chosen on 8000-8019):
# NBV and random, chunks of five: `run.sh nine A`, `run.sh nine B`.
if [ "${1:-}" = nine ]; then
  if [ "${2:-}" = A ]; then seeds="9000 9010 9020"; else seeds="9005 9015 9025"; fi
  for s in $seeds; do mv15 nbv $s; mv15 random $s; done
  exit
fi
( mv15 nbv 7020; mv15 random 7020 ) &
( mv15 nbv 7025; mv15 random 7025 ) &
wait
