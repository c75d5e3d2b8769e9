#!/usr/bin/env python3
"""The project's NCC search against OpenCV's matchTemplate, same run, same data.

For every search area of the vision table (64x64 .. 640x480, a 32x32
template), this times:
- OpenCV: cv2.matchTemplate(area, template, cv2.TM_CCOEFF_NORMED) and
  cv2.minMaxLoc, with cv2.setNumThreads(1), the median of --repeat warm calls;
- the project: `chameleon vision match --window X,Y,W,H --repeat N --json`
  on the same picture and template files, its `search_micros` (the median of
  N warm searches' score map and peak: what OpenCV's call does), its `micros`
  (the same searches with the sub-pixel refinement) and the cold first call.
and prints a Markdown table with the ratios project / OpenCV, how the
project computed the cross term (kernel or fft), whether the two found the
same integer peak, and the load average before and after (`os.getloadavg`,
what `uptime` prints): the machine may be shared.

Each area is measured in --rounds rounds that alternate OpenCV and the
project, so that both see the same load on a shared machine; the table has
the medians over the rounds, the median of the rounds' ratios and the worst
round's.

Usage: python3 benches/opencv_compare.py [--repeat 200] [--rounds 7] [--bin target/release/chameleon]
If cv2 cannot be imported, opencv-python-headless (and numpy) are installed
with pip into a virtual environment, target/opencv-venv, and the script runs
again there; the binary is built with `cargo build --release` if it does not
exist.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

AREAS = [(64, 64), (96, 96), (128, 128), (192, 192), (320, 240), (640, 480)]
TEMPLATE = 32
FRAME_W, FRAME_H = 640, 480


VENV = os.path.join("target", "opencv-venv")


def ensure_opencv():
    """Imports cv2 and numpy, or installs opencv-python-headless with pip into
    a virtual environment under target/ (the system's Python may refuse pip
    installs) and runs this script again with that environment's Python."""
    try:
        import cv2  # noqa: F401
        import numpy  # noqa: F401
        return
    except ImportError:
        pass
    python = os.path.join(VENV, "bin", "python")
    if os.path.abspath(sys.executable) == os.path.abspath(python):
        sys.exit("opencv-python-headless is not importable even in " + VENV)
    if not os.path.exists(python):
        subprocess.run([sys.executable, "-m", "venv", VENV], check=True)
    subprocess.run(
        [python, "-m", "pip", "install", "--quiet", "opencv-python-headless"], check=True
    )
    os.execv(python, [python] + sys.argv)


def scene(np, cv2):
    """A deterministic textured 640x480 frame: smoothed noise at two scales."""
    rng = np.random.default_rng(20)
    coarse = cv2.GaussianBlur(rng.normal(0, 1, (FRAME_H, FRAME_W)), (0, 0), 6.0)
    fine = cv2.GaussianBlur(rng.normal(0, 1, (FRAME_H, FRAME_W)), (0, 0), 1.5)
    field = coarse / coarse.std() * 35 + fine / fine.std() * 15 + 128
    return np.clip(field, 0, 255).astype(np.uint8)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--bin", default=os.path.join("target", "release", "chameleon"))
    args = parser.parse_args()
    ensure_opencv()
    import cv2
    import numpy as np

    if not os.path.exists(args.bin):
        subprocess.run(["cargo", "build", "--release", "--bin", "chameleon"], check=True)
    cv2.setNumThreads(1)
    load_before = os.getloadavg()
    frame = scene(np, cv2)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        frame_path = os.path.join(tmp, "frame.png")
        cv2.imwrite(frame_path, frame)
        for w, h in AREAS:
            # The area centred in the frame; the template cut a little off
            # its centre, so the peak is not at the middle of the map.
            x0, y0 = (FRAME_W - w) // 2, (FRAME_H - h) // 2
            tx, ty = x0 + (w - TEMPLATE) // 2 + 5, y0 + (h - TEMPLATE) // 2 - 3
            template = frame[ty : ty + TEMPLATE, tx : tx + TEMPLATE].copy()
            template_path = os.path.join(tmp, f"t{w}x{h}.png")
            cv2.imwrite(template_path, template)
            area = frame[y0 : y0 + h, x0 : x0 + w]

            def opencv_call():
                r = cv2.matchTemplate(area, template, cv2.TM_CCOEFF_NORMED)
                return cv2.minMaxLoc(r)

            opencv_call()
            # Rounds alternate the two, so that both see the same load; each
            # side's figure is the median of its rounds' medians, and the
            # ratio column the median of the rounds' own ratios.
            rounds = []
            for _ in range(args.rounds):
                times = []
                for _ in range(args.repeat):
                    t0 = time.perf_counter_ns()
                    _, best, _, loc = opencv_call()
                    times.append((time.perf_counter_ns() - t0) / 1000.0)
                opencv_us = statistics.median(times)
                out = subprocess.run(
                    [
                        args.bin, "vision", "match",
                        "--template", template_path, "--image", frame_path,
                        "--window", f"{x0},{y0},{w},{h}",
                        "--repeat", str(args.repeat), "--json",
                    ],
                    check=True, capture_output=True, text=True,
                )
                report = json.loads(out.stdout)
                rounds.append((opencv_us, report))
            # The project reports the template's centre; OpenCV its top-left.
            px = round(report["x"] - (TEMPLATE - 1) / 2)
            py = round(report["y"] - (TEMPLATE - 1) / 2)
            same = (px, py) == (x0 + loc[0], y0 + loc[1])

            def median_of(f):
                return statistics.median(f(o, r) for o, r in rounds)

            rows.append((
                w, h,
                median_of(lambda o, r: r["search_micros"]),
                median_of(lambda o, r: r["search_micros"] / o),
                median_of(lambda o, r: r["micros"]),
                median_of(lambda o, r: r["micros"] / o),
                median_of(lambda o, r: r["cold_micros"]),
                median_of(lambda o, r: o),
                max(r["search_micros"] / o for o, r in rounds),
                max(r["micros"] / o for o, r in rounds),
                same, report["score"], best, report["cross_term"],
            ))
    load_after = os.getloadavg()
    print(f"NCC search, {TEMPLATE}x{TEMPLATE} template, median of {args.repeat} warm calls, "
          f"{args.rounds} alternating rounds, "
          f"OpenCV {cv2.__version__} with 1 thread; load average "
          f"{load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f} before, "
          f"{load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f} after")
    print()
    print("| search area | OpenCV | project, search | ratio | worst round | cross term "
          "| project, search + sub-pixel | ratio | worst round | (cold) | same peak |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (w, h, search, ratio, ours, ours_ratio, cold, theirs, worst, ours_worst, same, s_ours,
         s_cv, cross) in rows:
        print(f"| {w}x{h} | {theirs:,.0f} us | {search:,.0f} us | {ratio:.2f} | {worst:.2f} "
              f"| {cross} | {ours:,.0f} us | {ours_ratio:.2f} | {ours_worst:.2f} | {cold:,.0f} us "
              f"| {'yes' if same else 'NO'} ({s_ours:.4f} / {s_cv:.4f}) |")


if __name__ == "__main__":
    main()
