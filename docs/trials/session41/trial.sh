# Sourced by run.sh and rerun.sh: one chunk of twenty-scan trials, JSON and stderr beside.
# Run from the repo root with a release build at $BIN (default target/release/ff3d).
BIN=${BIN:-target/release/ff3d}
OUT=docs/trials/session41
run() { # planner first-seed trials
  "$BIN" trial --trials "$3" --seed "$2" --scans-per-view 20 -p map.min_observations:=5 --planners "$1" --json \
    > "$OUT/$1_s$2_scans20_mo5.json" 2> "$OUT/$1_s$2_scans20_mo5.log"
}
