#!/usr/bin/env bash
# Session 57, the build of 483d4d5: the paper's protocol (one scan a pose, threshold 1, every
# default: the issue's own command with 30 scenes) on seeds 8000-8029 and 9000-9029, as session
# 56 ran it on 7000-7029 (`session56/run.sh one`). The random view and the sweep run apart here
# (each planner's trial draws from its own generator, seeded by the scene and the planner, so
# apart or together they give the same views). Two lanes: `one.sh A`, `one.sh B`.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session57
one() { "$BIN" trial --trials 30 --seed $2 --planners $1 --json > $OUT/$1_s$2_scans1.json 2> $OUT/$1_s$2_scans1.log; }
if [ "${1:-}" = A ]; then
  one nbv 8000; one random 8000; one nbv 9000
else
  one sweep 8000; one random 9000; one sweep 9000
fi
