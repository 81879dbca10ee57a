#!/usr/bin/env bash
# Attacks the daemon as a hostile file, client or careless user would (issue 28): bad
# captures, bad configurations, signals, closed outputs, refused paths, 1024 idle clients, a
# connect/close loop and a 2,000-connection + 20 s connect/close flood. Prints one row per
# probe (outcome, exit status, peak RSS, descriptors, message) and the flood's figures.
# Exit status 0 when every probe had the expected outcome. Not run by CI (about 2 minutes).
#
#   scripts/attack.sh            # builds the release binary first
#   scripts/attack.sh BIN        # attacks BIN
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-}
if [ -z "$bin" ]; then
  nice -n 15 cargo build --release --quiet
  bin=target/release/m6e-track
fi
# Its own descriptor limit, for the clients (the daemon's is what it inherits from here).
ulimit -n "$(ulimit -Hn)" 2>/dev/null || true
exec python3 scripts/attack.py "$(realpath "$bin")"
