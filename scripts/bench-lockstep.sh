#!/usr/bin/env bash
# Lockstep throughput: runs missions under `shoal up --lockstep` (release build), checks
# that each run folder is byte-identical to `shoal sim`'s, and prints simulated seconds
# per wall second over Zenoh (the wall time includes starting the processes).
# Usage: scripts/bench-lockstep.sh [MISSION ...]
set -euo pipefail
missions=${*:-configs/paper/fig2-constrained.toml configs/chain-16.toml}
cargo build --release --quiet
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
printf "%-40s %8s %10s %8s %12s %s\n" mission vehicles mission_s wall_s sim_s_per_s identical
for m in $missions; do
  name=$(basename "$m" .toml)
  ./target/release/shoal sim "$m" --out "$out/sim-$name" --quiet
  t0=$(python3 -c "import time; print(time.time())")
  ./target/release/shoal up "$m" --lockstep --out "$out/up-$name" >/dev/null 2>"$out/up-$name.err"
  t1=$(python3 -c "import time; print(time.time())")
  same=yes
  for f in summary.json trace.csv events.jsonl; do
    cmp -s "$out/sim-$name/$f" "$out/up-$name/$f" || same="no ($f)"
  done
  python3 - "$m" "$t0" "$t1" "$same" "$out/sim-$name/summary.json" <<'PY'
import json, sys, tomllib
m, t0, t1, same, summ = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4], sys.argv[5]
mission = tomllib.load(open(m, "rb"))
d = mission["duration_s"]
wall = t1 - t0
print(f"{m:<40} {len(mission['vehicle']):8d} {d:10.0f} {wall:8.1f} {d / wall:12.1f} {same}")
PY
done
