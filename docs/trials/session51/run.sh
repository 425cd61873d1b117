#!/usr/bin/env bash
# Session 51: NBV with nbv.current_view_in_frame on scenes 7000-7029 (ten scans a pose,
# threshold 5), two lanes; compare with docs/trials/session35/nbv_s7000_scans10.json.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
for S in 7000 7015; do
  "$BIN" trial --trials 15 --seed $S --scans-per-view 10 -p map.min_observations:=5 \
    -p nbv.current_view_in_frame:=true --planners nbv --json \
    > docs/trials/session51/nbv_inframe_s${S}_scans10.json 2> docs/trials/session51/nbv_inframe_s${S}.log &
done
wait
