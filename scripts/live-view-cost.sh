#!/bin/sh
# The daemon's CPU and its frame-to-command latency with the live view off,
# then on with one Foxglove client (examples/live_client.rs) subscribed to
# every channel: the default configuration, both cameras at 30 Hz, at
# wall-clock speed, release build (the build the service runs).
#
# CPU is the process' utime + stime from /proc/PID/stat over its whole run,
# as a percentage of one core. Latency is each recorded cycle's t_s (the
# wall clock when the control task had decided the commands) minus its
# captured_s (the frame's exposure): it includes the simulated camera's
# configured delivery delay (sim.camera.latency_frames frames) plus vision,
# control and any wait for a core, which is what a client could add to.
# Usage: scripts/live-view-cost.sh [SECONDS]
set -eu
seconds=${1:-30}
cargo build --quiet --release --bin chameleon --example live_client
bin=target/release/chameleon
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
ticks=$(getconf CLK_TCK)

# CPU seconds of PID so far.
cpu() { awk -v t="$ticks" '{ print ($14 + $15) / t }' "/proc/$1/stat"; }

# Median, 99th percentile and worst of t_s - captured_s over the cycles of
# a recording, in milliseconds.
latency() {
    python3 - "$1" <<'PY'
import json, sys
lat = []
with open(sys.argv[1]) as f:
    for line in f:
        r = json.loads(line)
        if r.get("kind") == "cycle":
            lat.append(1000.0 * (r["t_s"] - r["captured_s"]))
lat.sort()
if not lat:
    sys.exit("no cycle in the recording")
pick = lambda q: lat[min(len(lat) - 1, int(q * len(lat)))]
print(f"frame to command {pick(0.5):.1f} ms median, {pick(0.99):.1f} ms p99, "
      f"{lat[-1]:.1f} ms worst over {len(lat)} cycles")
PY
}

measure() { # label, config file, client or none
    "$bin" run --config "$2" --realtime --duration "$seconds" \
        --record "$work/record.jsonl" >"$work/summary" 2>"$work/log" &
    pid=$!
    if [ "$3" = client ]; then
        target/release/examples/live_client ws://127.0.0.1:8765 $((seconds - 4)) >"$work/client" &
        client=$!
    fi
    # Sample just before the run ends (the process is gone after).
    sleep $((seconds - 1))
    used=$(cpu "$pid")
    wait "$pid"
    [ "$3" = client ] && wait "$client" && cat "$work/client"
    echo "$1: $(echo "$used $((seconds - 1))" | awk '{ printf "%.1f%% of one core (%.2f s CPU in %d s)", 100 * $1 / $2, $1, $2 }')"
    echo "$1: $(latency "$work/record.jsonl")"
}

sed 's/^live_view = "off"/live_view = "127.0.0.1:8765"/' config/default.toml >"$work/live.toml"
grep -q '^live_view = "127.0.0.1:8765"' "$work/live.toml"
measure "live view off" config/default.toml none
measure "live view on, one client" "$work/live.toml" client
