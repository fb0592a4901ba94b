#!/usr/bin/env bash
# Compares `shoal bench` of this checkout against revision REV, in one run on this
# machine: builds REV's release in a scratch git worktree (removed after) and this
# checkout's, then runs both benches interleaved RUNS times (default 5) on MISSION
# (default configs/paper/fig2-constrained.toml, each tree's own copy of it) and prints
# the median of each one's "simulated s per wall s (mean)" and their ratio.
# Usage: scripts/bench-compare.sh REV [MISSION [RUNS [SECONDS]]]
# SECONDS (default 5) is each bench run's --seconds.
set -euo pipefail
rev=${1:?usage: scripts/bench-compare.sh REV [MISSION [RUNS [SECONDS]]]}
mission=${2:-configs/paper/fig2-constrained.toml}
runs=${3:-5}
seconds=${4:-5}
here=$(git rev-parse --show-toplevel)
scratch=$(mktemp -d)
wt="$scratch/shoal-$(git rev-parse --short "$rev")"
git -C "$here" worktree add --detach --quiet "$wt" "$rev"
trap 'git -C "$here" worktree remove --force "$wt"; rm -rf "$scratch"' EXIT
echo "building $rev in $wt and this checkout (release)..." >&2
(cd "$wt" && cargo build --release --quiet --bin shoal)
(cd "$here" && cargo build --release --quiet --bin shoal)
rate() { # DIR: one bench run there, its simulated seconds per wall second (mean)
  (cd "$1" && ./target/release/shoal bench "$mission" --seconds "$seconds") |
    sed -n 's/^sim .*: \([0-9]*\) simulated s per wall s (mean).*/\1/p'
}
old=(); new=()
for i in $(seq 1 "$runs"); do
  old+=("$(rate "$wt")"); new+=("$(rate "$here")")
  echo "run $i: $rev ${old[-1]}, this checkout ${new[-1]}" >&2
done
python3 - "$rev" "$mission" "${old[*]}" "${new[*]}" <<'PY'
import statistics as st, sys
rev, mission, old, new = sys.argv[1], sys.argv[2], sys.argv[3].split(), sys.argv[4].split()
o, n = st.median(map(float, old)), st.median(map(float, new))
print(f"shoal bench {mission}, median of {len(old)} interleaved runs (simulated s per wall s):")
print(f"  {rev}: {o:,.0f}")
print(f"  this checkout: {n:,.0f}  ({n / o:.2f} times {rev})")
PY
