#!/usr/bin/env bash
# Session 41 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). Two lanes; each invocation writes its JSON when it ends, so
# the runs are cut in chunks (trial k of a run with --seed S is scene S+k-1, so chunks of one
# seed range are the scenes one long run would make).
set -euo pipefail
# Twenty scans a pose (2 s at 10 Hz), threshold 5, every scan alone: the rest of the 90 scenes
# (session 40 ran 7000-7020 and 8000-8020), then the random-view baseline with the same dwell
# on the scenes 7000-7014 and 8000-8014.
source docs/trials/session41/trial.sh
lane() { # seed-base-a seed-base-b
  run nbv "$1" 9
  run nbv "$2" 8
  run nbv $(($2 + 8)) 7
  run random "$3" 8
  run random $(($3 + 8)) 7
}
lane 7021 9000 7000 &
lane 8021 9015 8000 &
wait
