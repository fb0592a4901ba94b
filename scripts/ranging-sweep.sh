#!/usr/bin/env bash
# Regenerates README "Fusion"'s sweep: configs/beyond-paper/lake-asv.toml (ranges fused,
# as it is) over the compass's heading bias (navigation.heading_bias_sd_deg 0/1/2/5°),
# the modem's timing jitter (channel.ranging.jitter_sd_s 0.3/5/20 ms) and the exchange
# period (channel.period_s 10/20/40 s), one factor at a time with the others at the
# mission's values (2°, 5 ms, 20 s), seeds 1..N (default 20). Each factor is one
# `shoal sweep` crossing the guidance law (the paper's, `{law="paper"}`: delta 10 m,
# chi = (3/pi) atan, or shoal's, `{law="shoal"}`) with the predictor (the paper's
# `dead-reckoning` or shoal's `mission`), so the two methods and the two halves of
# the difference are all measured. Prints a table (heading-frame RMS error against the
# truth after settle_s, median / p90 over every follower and seed) and writes each
# factor's plot (the same figure's mean and p5-p95, followers pooled) to
# docs/ranging-sweep-<factor>.svg.
# Usage: scripts/ranging-sweep.sh [N]
# SHOAL_BIN=target/debug/shoal uses that binary instead of building a release (the
# figures are the same: runs are deterministic). OUT=DIR keeps the sweep folders there
# (default: a temporary folder, removed).
set -euo pipefail
seeds=${1:-20}
[[ "$seeds" =~ ^[0-9]+$ ]] || { echo "usage: $0 [N]" >&2; exit 2; }
cd "$(dirname "$0")/.."
if [ -z "${SHOAL_BIN:-}" ]; then
  cargo build --release --quiet
  SHOAL_BIN=./target/release/shoal
fi
mission=configs/beyond-paper/lake-asv.toml
if [ -n "${OUT:-}" ]; then out=$OUT; mkdir -p "$out"; else out=$(mktemp -d); trap 'rm -rf "$out"' EXIT; fi
factors=(
  "bias navigation.heading_bias_sd_deg=0,1,2,5"
  "jitter channel.ranging.jitter_sd_s=0.0003,0.005,0.02"
  "period channel.period_s=10,20,40"
)
for f in "${factors[@]}"; do
  name=${f%% *}; set=${f#* }
  echo "ranging sweep: $name ($set), $seeds seeds x 4 methods" >&2
  rm -rf "${out:?}/$name"
  "$SHOAL_BIN" sweep "$mission" --quiet --seeds "$seeds" --seed-base 1 --out "$out/$name" \
    --set "$set" \
    --set 'vehicle.*.guidance={law="paper"},{law="shoal"}' \
    --set 'vehicle.*.predictor=dead-reckoning,mission' \
    --plot heading_frame.rms_error_m --pool-followers
  cp "$out/$name/sweep.svg" "docs/ranging-sweep-$name.svg"
done
python3 - "$out" <<'PY'
import csv, sys, statistics as st
out = sys.argv[1]
def q(xs, p):
    xs = sorted(xs); return xs[min(len(xs) - 1, int(p * (len(xs) - 1) + 0.5))]
methods = [('{law="paper"}', "dead-reckoning", "paper law, dead reckoning"),
           ('{law="shoal"}', "mission", "shoal's law, mission predictor (the defaults)"),
           ('{law="paper"}', "mission", "paper law, mission predictor"),
           ('{law="shoal"}', "dead-reckoning", "shoal's law, dead reckoning")]
units = {"navigation.heading_bias_sd_deg": (1, "°"), "channel.ranging.jitter_sd_s": (1000, " ms"),
         "channel.period_s": (1, " s")}
print("| factor | value | " + " | ".join(m[2] for m in methods) + " |")
print("| --- | --- |" + " --- |" * len(methods))
for name in ["bias", "jitter", "period"]:
    rows = list(csv.DictReader(open(f"{out}/{name}/sweep.csv")))
    key = [k for k in rows[0] if k not in ("run", "vehicle.*.guidance", "vehicle.*.predictor")][0]
    values = list(dict.fromkeys(r[key] for r in rows))
    for v in values:
        cells = []
        for g, p, _ in methods:
            xs = [float(r["heading_frame.rms_error_m"]) for r in rows
                  if r[key] == v and r["vehicle.*.guidance"] == g and r["vehicle.*.predictor"] == p]
            cells.append(f"{st.median(xs):.1f} / {q(xs, 0.9):.1f}")
        scale, unit = units[key]
        shown = f"{float(v) * scale:g}{unit}"
        print(f"| {key} | {shown} | " + " | ".join(cells) + " |")
PY
