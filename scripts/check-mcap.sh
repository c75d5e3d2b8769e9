#!/bin/sh
# Records the default run (20 s of virtual time) as MCAP and as JSON lines and
# checks the MCAP file with an independent reader, the `mcap` Python package,
# installed into a virtual environment here (scripts/mcap_check.py).
# Usage: scripts/check-mcap.sh [SECONDS]   (from the repository's root)
set -eu
seconds=${1:-20}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# CHAMELEON=path: a binary already built.
bin=${CHAMELEON:-target/debug/chameleon}
[ -n "${CHAMELEON:-}" ] || cargo build --quiet --bin chameleon
# The same start time for both: the two runs are then the same records.
export SOURCE_DATE_EPOCH=1800000000
"$bin" run --duration "$seconds" --record "$work/run.mcap" >/dev/null
"$bin" run --duration "$seconds" --record "$work/run.jsonl" >/dev/null
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet mcap
ls -l "$work/run.mcap" "$work/run.jsonl"
"$work/venv/bin/python" scripts/mcap_check.py "$work/run.mcap" "$work/run.jsonl"
