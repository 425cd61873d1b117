#!/usr/bin/env bash
# Session 46 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). NBV, Table 2's protocol (ten scans a pose, threshold 5), with
# every simulated camera image through JPEG at quality 95 and back before colouring
# (`topics.image_transport: compressed`, what image_transport's compressed plugin sends),
# paired with the raw renders run the same way on the same machine and build (and with session
# 35's raw run). Scenes 7000-7029, two lanes of 15 (trial k of --seed S is scene S+k-1).
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session46
run() { # first seed, transport, file suffix
  "$BIN" trial --trials 15 --seed "$1" --scans-per-view 10 -p map.min_observations:=5 -p topics.image_transport:="$2" --planners nbv --json \
    > "$OUT/nbv_s$1_scans10_$3.json" 2> "$OUT/nbv_s$1_scans10_$3.log"
}
run 7000 compressed jpeg &
run 7015 compressed jpeg &
wait
# The raw run was stopped after four scenes a lane (the .log files): all eight reproduced session
# 35's raw run to the last printed digit, so compare.py pairs with session 35's JSON.
run 7000 raw raw &
run 7015 raw raw &
wait
