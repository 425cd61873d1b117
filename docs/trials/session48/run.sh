#!/usr/bin/env bash
# Session 48 (2-core machine, no GPU). Run from the repo root with a release build at $BIN
# (default target/release/ff3d). Session 47's protocol and lanes (NBV, ten scans a pose,
# threshold 5, seeds 7000-7029; see docs/trials/session47/run.sh for BIN, W, TAG, EXTRA, S1, S2)
# with a detector trained from scratch for 12 epochs on arc and apple views with the hidden
# returns (`train --hidden-points`, commands in docs/trial-experiments.md "Session 48"), its
# results written here.
# EXTRA: more -p overrides, e.g. EXTRA="-p detect.score_threshold:=0.1" TAG=hidden_fresh_score010
set -euo pipefail
W=${W:-runs/ff3d_hidden_fresh.safetensors} TAG=${TAG:-hidden_fresh} OUT=docs/trials/session48 \
    exec bash "$(dirname "$0")/../session47/run.sh"
