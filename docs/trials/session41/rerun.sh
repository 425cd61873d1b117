#!/usr/bin/env bash
# Session 42: session 41 was cut off during its random-view runs, so the chunks whose JSON it had
# not written are run again (the trials are seeded: scene 8008, which session 41 had logged, came
# out the same). Scenes 7008-7014 are cut 3 + 4 to even the two lanes.
set -euo pipefail
source docs/trials/session41/trial.sh
{ run random 7000 8; run random 7008 3; } &
{ run random 8008 7; run random 7011 4; } &
wait
