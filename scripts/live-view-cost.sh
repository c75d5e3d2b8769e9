#!/bin/sh
# The daemon's CPU with the live view off, then on with one Foxglove client
# (examples/live_client.rs) subscribed to every channel: the default
# configuration, both cameras at 30 Hz, at wall-clock speed. CPU is the
# process' utime + stime from /proc/PID/stat over its whole run, as a
# percentage of one core. Usage: scripts/live-view-cost.sh [SECONDS]
set -eu
seconds=${1:-30}
cargo build --quiet --bin chameleon --example live_client
bin=target/debug/chameleon
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
ticks=$(getconf CLK_TCK)

# CPU seconds of PID so far.
cpu() { awk -v t="$ticks" '{ print ($14 + $15) / t }' "/proc/$1/stat"; }

measure() { # label, config file
    "$bin" run --config "$2" --realtime --duration "$seconds" >"$work/summary" 2>"$work/log" &
    pid=$!
    if [ "$3" = client ]; then
        target/debug/examples/live_client ws://127.0.0.1:8765 $((seconds - 4)) >"$work/client" &
        client=$!
    fi
    # Sample just before the run ends (the process is gone after).
    sleep $((seconds - 1))
    used=$(cpu "$pid")
    wait "$pid"
    [ "$3" = client ] && wait "$client" && cat "$work/client"
    echo "$1: $(echo "$used $((seconds - 1))" | awk '{ printf "%.1f%% of one core (%.2f s CPU in %d s)", 100 * $1 / $2, $1, $2 }')"
}

sed 's/^live_view = "off"/live_view = "127.0.0.1:8765"/' config/default.toml >"$work/live.toml"
grep -q '^live_view = "127.0.0.1:8765"' "$work/live.toml"
measure "live view off" config/default.toml none
measure "live view on, one client" "$work/live.toml" client
