#!/usr/bin/env bash
# Benchmarks the multi-process runtime: runs a mission (default fig2-constrained) under
# `shoal up` at increasing warps and compares each follower's rms_error_m with
# `shoal sim` (agreement: within 2 % or 0.5 m, whichever is larger), and prints the
# link overhead beyond the channel model (p50, p99, wall ms) and how many setpoints the
# frontseats dropped as expired (a spurious expiry: nothing failed in these runs).
# Usage: scripts/bench-up.sh [MISSION] [WARP ...]
set -euo pipefail
mission=${1:-configs/paper/fig2-constrained.toml}
shift || true
warps=${*:-20 50 100 200 400}
cargo build --release --quiet
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
./target/release/shoal sim "$mission" --out "$out/sim" --quiet
printf "%6s %10s %12s %12s %8s %8s %8s %8s %s\n" warp wall_s rms_up_m rms_sim_m diff_pct p50_ms p99_ms expired agrees
for w in $warps; do
  t0=$(python3 -c "import time; print(time.time())")
  if ! ./target/release/shoal up "$mission" --warp "$w" --out "$out/up-$w" >/dev/null 2>"$out/up-$w.err"; then
    printf "%6s  failed: %s\n" "$w" "$(tail -1 "$out/up-$w.err")"
    continue
  fi
  t1=$(python3 -c "import time; print(time.time())")
  python3 - "$w" "$(python3 -c "print($t1 - $t0)")" "$out/sim/summary.json" "$out/up-$w/summary.json" <<'PY'
import json, sys
w, wall, sim, up = sys.argv[1], float(sys.argv[2]), json.load(open(sys.argv[3])), json.load(open(sys.argv[4]))
ok = True
for f, m in sim["followers"].items():
    a, b = up["followers"][f]["rms_error_m"], m["rms_error_m"]
    ok &= abs(a - b) <= max(0.02 * b, 0.5)
r = up["runtime"]
f = next(iter(sim["followers"]))
a, b = up['followers'][f]['rms_error_m'], sim['followers'][f]['rms_error_m']
# Setpoints the frontseats dropped as expired: none should, in a run without failures.
expired = sum(up["safety"]["expired_setpoints"].values())
print(f"{w:>6} {wall:10.1f} {a:12.3f} {b:12.3f} {(a - b) / b * 100:+8.2f} "
      f"{r['link_overhead_p50_ms']:8.2f} {r['link_overhead_p99_ms']:8.2f} {expired:8d} {'yes' if ok else 'NO'}")
PY
done
