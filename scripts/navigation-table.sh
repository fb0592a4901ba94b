#!/usr/bin/env bash
# Regenerates README "Navigation error"'s table of missions: each MISSION over seeds
# 1..N (default 20), as it is (shoal's defaults: compass navigation unless the file
# names another, model mismatch 0.1, ranges fused where the channel gives them), with
# ranging off, and in the paper's world (every vehicle's navigation perfect, no model
# mismatch). Prints per mission the median and p90, over every follower and seed, of
# the formation RMS error against the truth, with ranging off, as the followers
# believed it, and in the perfect world; then each mission's navigation honesty pooled
# over every vehicle and seed (the share of samples within the stated 2-D 95 % radius,
# and the median stated deviation against the median true RMS error) and, where agents
# fuse ranges, the same of their estimates.
# Usage: scripts/navigation-table.sh [N] MISSION...
# SHOAL_BIN=target/debug/shoal uses that binary instead of building a release (the
# figures are the same: runs are deterministic). Runs two at a time (JOBS=N for more).
set -euo pipefail
seeds=20
if [[ "${1:-}" =~ ^[0-9]+$ ]]; then seeds=$1; shift; fi
[ $# -gt 0 ] || { echo "usage: $0 [N] MISSION..." >&2; exit 2; }
if [ -z "${SHOAL_BIN:-}" ]; then
  cargo build --release --quiet
  SHOAL_BIN=./target/release/shoal
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for m in "$@"; do
  stem=$(basename "$m" .toml)
  for s in $(seq 1 "$seeds"); do
    echo "$m $out/$stem/as-is/$s seed=$s"
    echo "$m $out/$stem/off/$s seed=$s channel.ranging.enabled=false"
    echo "$m $out/$stem/perfect/$s seed=$s navigation.kind=\"perfect\" vehicle.*.navigation.kind=\"perfect\" sim.model_mismatch=0.0"
  done
done | xargs -P "${JOBS:-2}" -L 1 bash -c '
  m=$0; dir=$1; shift; args=(); for a in "$@"; do args+=(--set "$a"); done
  mkdir -p "$(dirname "$dir")"
  "'"$SHOAL_BIN"'" sim "$m" --quiet --out "$dir" "${args[@]}"'
python3 - "$out" "$seeds" "$@" <<'PY'
import json, sys, os, statistics as st
out, n, missions = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
def q(xs, p):
    xs = sorted(xs); return xs[min(len(xs) - 1, int(p * (len(xs) - 1) + 0.5))]
def load(stem, world):
    return [json.load(open(f"{out}/{stem}/{world}/{s}/summary.json")) for s in range(1, n + 1)]
print("| mission | followers | truth rms_error_m, median / p90 | ranging off, median / p90 | belief, median / p90 | perfect navigation, median / p90 |")
print("| --- | --- | --- | --- | --- | --- |")
honesty = []
for m in missions:
    stem = os.path.basename(m)[:-5]
    runs, off, perfect = load(stem, "as-is"), load(stem, "off"), load(stem, "perfect")
    fs = sorted(runs[0]["followers"])
    t = [r["followers"][f]["rms_error_m"] for r in runs for f in fs]
    o = [r["followers"][f]["rms_error_m"] for r in off for f in fs]
    b = [r["followers"][f]["belief"]["rms_error_m"] for r in runs for f in fs]
    p = [r["followers"][f]["rms_error_m"] for r in perfect for f in fs]
    print(f"| {stem} | {len(fs)} | {st.median(t):.2f} / {q(t, 0.9):.2f} | {st.median(o):.2f} / {q(o, 0.9):.2f} | {st.median(b):.2f} / {q(b, 0.9):.2f} | {st.median(p):.2f} / {q(p, 0.9):.2f} |")
    nav = [v for r in runs for v in r["navigation"].values()]
    est = [v for v in nav if "est_rms_error_m" in v]
    fused = (f"{st.mean(v['est_within_95_fraction'] for v in est):.3f} | "
             f"{st.median(v['est_median_sd_m'] for v in est):.2f} | "
             f"{st.median(v['est_rms_error_m'] for v in est):.2f}") if est else "- | - | -"
    honesty.append((stem, st.mean(v["within_95_fraction"] for v in nav),
                    st.median(v["median_sd_m"] for v in nav), st.median(v["rms_error_m"] for v in nav), fused))
print("\n| mission | within_95_fraction, pooled | stated sd_m, median | navigation rms_error_m, median | estimate: within_95_fraction, pooled | stated sd_m, median | rms_error_m, median |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for stem, w, sd, e, fused in honesty:
    print(f"| {stem} | {w:.3f} | {sd:.2f} | {e:.2f} | {fused} |")
PY
