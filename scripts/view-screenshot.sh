#!/usr/bin/env bash
# Takes docs/view.png again: the live-view test (shoal up
# configs/beyond-paper/chain-5.toml --warp 20 --view in headless Chromium) with
# SHOAL_VIEW_SCREENSHOT set, so the picture in README is of the current code, from a
# release build (a loaded debug build once stalled the followers in the picture).
# Needs chromium (the test installs it with apt-get as root).
set -euo pipefail
cd "$(dirname "$0")/.."
SHOAL_VIEW_SCREENSHOT="$PWD/docs/view.png" \
  cargo test --release --locked -p shoal --test it view::shoal_up_view_shows_a_chain_of_five_live_in_headless_chromium
echo "wrote docs/view.png"
