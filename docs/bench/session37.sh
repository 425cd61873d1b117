#!/usr/bin/env bash
# Session 37: the README's performance benchmarks on this session's machine (2-core AMD EPYC
# VM, no GPU; sessions 1-36 measured a 2-core Intel Xeon VM), the machine otherwise idle. Each
# prints one JSON object; they are collected into $OUT (default docs/bench/session37.jsonl).
# Run from the repo root after `cargo build --release`.
set -euo pipefail
BIN=${BIN:-target/release/ff3d}
OUT=${OUT:-docs/bench/session37.jsonl}
: > "$OUT"
run() { echo "== $*" >&2; "$BIN" "$@" --json | jq -c --arg cmd "ff3d $*" '{command: $cmd} + .' >> "$OUT"; }
run bench nbv
run bench nbv
run bench colorize
run bench colorize
run bench detect --executor cpu
run bench detect --executor cpu --config paper
run bench node
run bench node -p refine.enabled:=false
run bench sim
run bench detect --executor gpu --weights models/ff3d_compact.safetensors
