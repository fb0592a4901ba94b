#!/usr/bin/env bash
# Regenerates the "Reproducing the paper" results: runs every configs/paper mission,
# copies its plots into docs/paper/ and prints the README table rows.
# Usage: scripts/paper-results.sh   (from the repository root)
set -euo pipefail
cargo build --release --quiet
mkdir -p docs/paper
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for cfg in fig2-ideal fig2-constrained fig6-original fig6-improved lake; do
  ./target/release/shoal sim "configs/paper/$cfg.toml" --out "$out/$cfg" --quiet
  cp "$out/$cfg/trajectory.svg" "docs/paper/$cfg-trajectory.svg"
  cp "$out/$cfg/errors.svg" "docs/paper/$cfg-errors.svg"
  python3 - "$cfg" "$out/$cfg/summary.json" <<'PY'
import json, sys
cfg, path = sys.argv[1], sys.argv[2]
s = json.load(open(path))
m = s["followers"]["auv2"]; l = s["links"]["auv1->auv2"]
r = l.get("requests")
req = f"{r['sent']}/{r['delivered']}/{r['lost']}" if r else "-"
print(f"| {cfg} | {m['rms_ex_m']:.3f} | {m['rms_ey_m']:.3f} | {m['rms_error_m']:.3f} | "
      f"{m['max_error_m']:.3f} | {m['p95_error_m']:.3f} | {m['final_error_m']:.3f} | "
      f"{l['sent']}/{l['delivered']}/{l['lost']} | {req} |")
PY
done
