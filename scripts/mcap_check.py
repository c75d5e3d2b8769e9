#!/usr/bin/env python3
"""Reads a chameleon MCAP recording with the `mcap` Python package (an
implementation independent of the Rust writer) and checks it against the
JSON-lines recording of the same run: every channel present, one status,
numbers and annotations message per control cycle of each side, one /tf per
cycle, one /chameleon/record message per JSON line, the header first.

Usage: mcap_check.py RUN.mcap RUN.jsonl
Prints the per-channel counts as JSON; exits 1 with the reason on a mismatch.
"""
import json
import sys
from collections import Counter

from mcap.reader import make_reader


def main(mcap_path, jsonl_path):
    with open(jsonl_path) as f:
        lines = [json.loads(line) for line in f if line.strip()]
    header = lines[0]
    sides = header["sides"]
    cycles = Counter(l["side"] for l in lines if l["kind"] == "cycle")
    plans = sum(1 for l in lines if l["kind"] == "plan")

    counts = Counter()
    records = []
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        f.seek(0)
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            counts[channel.topic] += 1
            if channel.topic == "/chameleon/record":
                records.append(json.loads(message.data))

    problems = []
    expected = {"/tf", "/planner/belief", "/planner/plan", "/chameleon/header",
                "/chameleon/end", "/chameleon/record"}
    for side in sides:
        for topic in ("image", "calibration", "annotations", "status", "numbers"):
            expected.add(f"/{side}/{topic}")
    missing = sorted(expected - set(counts))
    if missing:
        problems.append(f"channels without messages: {missing}")
    for side in sides:
        for topic in ("status", "numbers", "annotations"):
            n = counts[f"/{side}/{topic}"]
            if n != cycles[side]:
                problems.append(f"/{side}/{topic}: {n} messages, {cycles[side]} cycles")
    if counts["/tf"] != sum(cycles.values()):
        problems.append(f"/tf: {counts['/tf']} messages, {sum(cycles.values())} cycles")
    if counts["/planner/plan"] != plans:
        problems.append(f"/planner/plan: {counts['/planner/plan']} messages, {plans} plans")
    if records != lines:
        problems.append(f"/chameleon/record differs from the JSON lines "
                        f"({len(records)} against {len(lines)})")
    meta = metadata.get("chameleon", {})
    for key in ("format", "format_version", "chameleon_version", "start_unix_s",
                "config_text", "config_resolved"):
        if key not in meta:
            problems.append(f"metadata `chameleon` has no {key}")
    print(json.dumps({"cycles": dict(cycles), "counts": dict(sorted(counts.items())),
                      "metadata": {k: (v if len(v) < 80 else f"{len(v)} characters")
                                   for k, v in meta.items()}}, indent=1))
    if problems:
        for p in problems:
            print("MISMATCH:", p, file=sys.stderr)
        return 1
    print(f"ok: {len(counts)} channels, {sum(counts.values())} messages, "
          f"every per-cycle channel equal to the cycles", file=sys.stderr)
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
