#!/usr/bin/env bash
# Session 46 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). NBV, Table 2's protocol (ten scans a pose, threshold 5), with
# every simulated camera image through JPEG at quality 95 and back before colouring
# (`topics.image_transport: compressed`, what image_transport's compressed plugin sends),
# paired with session 35's run on the raw renders (this build reproduces its scene 7000 to the
# last digit). Scenes 7000-7029, two lanes of 15 (trial k of --seed S is scene S+k-1).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session46
run() {
  "$BIN" trial --trials 15 --seed "$1" --scans-per-view 10 -p map.min_observations:=5 -p topics.image_transport:=compressed --planners nbv --json \
    > "$OUT/nbv_s$1_scans10_jpeg.json" 2> "$OUT/nbv_s$1_scans10_jpeg.log"
}
run 7000 &
run 7015 &
wait
