#!/usr/bin/env bash
# Regenerates README "Navigation error": runs MISSION (default the mixed fleet of
# configs/navigation/mixed-3.toml) for seeds 1..N (default 20) with shoal sim, then
# prints, per vehicle whose navigation is not perfect, the median and p90 over the seeds
# of its navigation's RMS error against the truth, the mean share of samples within the
# stated 2-D 95 % radius and the median stated deviation (and, where its agent fuses
# ranges, its estimate's RMS error and share within); then per follower the median
# and p90 of its formation RMS error against the truth, and the median as it believed it.
# Usage: scripts/navigation-results.sh [MISSION [N [--set KEY=VALUE ...]]]
# SHOAL_BIN=target/debug/shoal uses that binary instead of building a release (the
# figures are the same: runs are deterministic).
set -euo pipefail
mission=${1:-configs/navigation/mixed-3.toml}
seeds=${2:-20}
shift $(( $# > 2 ? 2 : $# ))
if [ -z "${SHOAL_BIN:-}" ]; then
  cargo build --release --quiet
  SHOAL_BIN=./target/release/shoal
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for s in $(seq 1 "$seeds"); do
  "$SHOAL_BIN" sim "$mission" --quiet --out "$out/seed-$s" --set "seed=$s" "$@"
done
python3 - "$out" "$seeds" <<'PY'
import json, sys, statistics as st
out, n = sys.argv[1], int(sys.argv[2])
runs = [json.load(open(f"{out}/seed-{s}/summary.json")) for s in range(1, n + 1)]
def q(xs, p):
    xs = sorted(xs); return xs[min(len(xs) - 1, int(p * (len(xs) - 1) + 0.5))]
print("| vehicle | navigation rms_error_m, median | p90 | within_95_fraction, mean | stated sd_m, median | estimate rms_error_m, median | its within_95_fraction, mean |")
print("| --- | --- | --- | --- | --- | --- | --- |")
pool = []
for v in sorted(runs[0].get("navigation", {})):
    rms = [r["navigation"][v]["rms_error_m"] for r in runs]
    w = [r["navigation"][v]["within_95_fraction"] for r in runs]
    sd = [r["navigation"][v]["median_sd_m"] for r in runs]
    est = [r["navigation"][v].get("est_rms_error_m") for r in runs]
    ew = [r["navigation"][v].get("est_within_95_fraction") for r in runs]
    fused = (f"{st.median(est):.2f} | {st.mean(ew):.3f}" if None not in est else "- | -")
    pool += w
    print(f"| {v} | {st.median(rms):.2f} | {q(rms, 0.9):.2f} | {st.mean(w):.3f} | {st.median(sd):.2f} | {fused} |")
if pool:
    print(f"\npooled within_95_fraction over every vehicle and seed: {st.mean(pool):.3f}")
print("\n| follower | rms_error_m against the truth, median | p90 | as it believed it (belief), median |")
print("| --- | --- | --- | --- |")
for f in sorted(runs[0]["followers"]):
    e = [r["followers"][f]["rms_error_m"] for r in runs]
    b = [r["followers"][f].get("belief", {}).get("rms_error_m", float("nan")) for r in runs]
    print(f"| {f} | {st.median(e):.2f} | {q(e, 0.9):.2f} | {st.median(b):.2f} |")
PY
