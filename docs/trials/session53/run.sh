#!/usr/bin/env bash
# Session 53: the rosette's default moved to [98.7025, -61] (a ratio within 0.003 % of phi: one
# scan covers the disc; it was [97.618034, -61], near 8/5). Session 52 ran NBV with these rates
# (its scene file docs/trials/session52/rosette_golden.json differs from today's default in no
# field): ten scans on 7000-7029, one scan on 7000-7029, and the held-out set at
# colorize.depth_tolerance_m 0.05. This adds, every default but the threshold: the random view
# (the planner's limits) with ten scans on 7000-7029, random and sweep with one scan on 7000-7029, the issue's own command, and the
# held-out set at today's depth tolerance (0.08). Two lanes.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session53
heldout() {
  "$BIN" dataset --seeds 2000..2020 --views 3 --out /tmp/s53/heldout > /dev/null 2>&1
  for w in ff3d_compact ff3d_compact_no_occlusion; do
    "$BIN" eval --weights models/$w.safetensors --data /tmp/s53/heldout --png $OUT/heldout_$w.pr.png --json > $OUT/heldout_$w.json 2> $OUT/heldout_$w.log
  done
}
# Ten-scan scenes took about 170 s each with two lanes (not the 90 s planned for), so the
# plan was cut to the random view on 7000-7029 with ten scans (paired with session 52's NBV
# runs on these rates); after the first two commands the lanes went on as below (chunks of 15,
# 8, 4 and 3 scenes). CI ran beside them.
ten() { "$BIN" trial --trials $3 --seed $2 --scans-per-view 10 -p map.min_observations:=5 --planners $1 --json > $OUT/$1_s$2_scans10.json 2> $OUT/$1_s$2_scans10.log; }
( ten random 7000 15; ten random 7023 4 ) &
( "$BIN" trial --trials 30 --seed 7000 --planners random,sweep --json > $OUT/random_sweep_s7000_scans1.json 2> $OUT/random_sweep_s7000_scans1.log
  "$BIN" trial --trials 6 --apples 9 --views 3 > $OUT/default6.txt 2> $OUT/default6.log
  heldout
  ten random 7015 8; ten random 7027 3 ) &
wait
