#!/usr/bin/env python3
"""Tracking suite of issue 15, through `chameleon sim` (the real driver session
and the byte-level emulator in virtual time).

  scripts/tracking-suite.py search   [--jobs N]  PID gain search on the training set
  scripts/tracking-suite.py compare  [--jobs N]  held-out suite x plant grid, MPC against PID
  scripts/tracking-suite.py saccades [--jobs N]  where the MPC's saccades start and whether they arrive
  scripts/tracking-suite.py seeds    [--jobs N] [--seeds N] SCENARIO...
                                                 one scenario's figures over seeds 1..N
  scripts/tracking-suite.py mpc      [--jobs N] [--set KEY=VALUE ...] [--plant NAME ...] [--json]
                                                the MPC alone on the training set and the
                                                held-out suite, with settings (a table variant)

The training set is the seed's runs of 7.3 (config/tracking/*.toml: the
sinusoids and constant accelerations); the held-out suite
(config/tracking/suite/*.toml) is never used to choose anything. `search`
scores a gain set by its mean time in the window over the training set on the
nominal plant (ties: the lower mean RMS pursuit error) and prints the ranking;
`compare` runs both laws with the gains of config/default.toml on every
held-out scenario and plant, and prints a Markdown table. `mpc` runs the MPC
with extra `--set` settings (for instance `mpc.tables_dir` and
`mpc.pursuit.horizon`, to measure a table variant) on both sets and the given
plants (default: nominal), and prints per scenario and per set the time in the
window, RMS pursuit error, losses, RMS commanded acceleration in pursuit and the
cycles where the unit's top speed cut the law's input; a choice made with it
is made on the training set, the held-out figures only check it.

`seeds` runs each scenario as it is but for its `seed` (the sensor noise): a
scenario near the edge of what the unit can follow turns on the noise, and one
seed's figure says little about a change (docs/bring-up.md).

Set CHAMELEON to the binary (default target/release/chameleon).
"""

import argparse
import concurrent.futures
import itertools
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("CHAMELEON", os.path.join(ROOT, "target/release/chameleon"))

TRAINING = [
    "sinusoid_0.7hz", "sinusoid_0.8hz", "sinusoid_0.9hz",
    "constant_accel_60", "constant_accel_105", "constant_accel_150",
]

# The plant grid of tests/tracking_scenarios.rs.
PLANTS = {
    "nominal": [],
    "weak motors (80 %)": ["sim.plant.accel_pos_s2=1600.0"],
    "two frames late": ["sim.camera.latency_frames=2"],
    "10 ms blur": ["sim.plant.exposure_s=0.01"],
    "10 ms jitter": ["sim.plant.command_jitter_s=0.01"],
}

# The gain grid of `search`: kp 1/s, ki 1/s^2, kd, feed_forward.
GRID = {
    "kp_per_s": [4.0, 8.0, 12.0, 16.0],
    "ki_per_s2": [0.0, 20.0],
    "kd": [0.0, 0.2],
    "feed_forward": [0.0, 0.5, 1.0],
}


def run(scenario, settings):
    cmd = [BIN, "sim", "--scenario", scenario, "--json"]
    for s in settings:
        cmd += ["--set", s]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout)["sides"][0]


def training_path(name):
    return os.path.join(ROOT, "config/tracking", name + ".toml")


def search(jobs):
    combos = [dict(zip(GRID, values)) for values in itertools.product(*GRID.values())]
    tasks = {}
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        for i, gains in enumerate(combos):
            settings = ['control.law="pid"'] + [f"control.pid.{k}={v}" for k, v in gains.items()]
            for name in TRAINING:
                tasks[(i, name)] = pool.submit(run, training_path(name), settings)
        results = {key: f.result() for key, f in tasks.items()}
    rows = []
    for i, gains in enumerate(combos):
        runs = [results[(i, name)] for name in TRAINING]
        window = sum(r["in_window"] for r in runs) / len(runs)
        rms = sum(r["rms_pursuit_error_deg"] for r in runs) / len(runs)
        losses = sum(r["losses"] for r in runs)
        rows.append((-window, rms, losses, gains))
    rows.sort(key=lambda r: (r[0], r[1]))
    print(f"{len(combos)} gain sets x {len(TRAINING)} training scenarios, nominal plant")
    print("| kp | ki | kd | feed_forward | mean in window | mean RMS error deg | losses |")
    print("|---|---|---|---|---|---|---|")
    for neg_window, rms, losses, g in rows[:12]:
        print(f"| {g['kp_per_s']:g} | {g['ki_per_s2']:g} | {g['kd']:g} | {g['feed_forward']:g} "
              f"| {-neg_window:.1%} | {rms:.3f} | {losses} |")


def compare(jobs):
    suite = os.path.join(ROOT, "config/tracking/suite")
    names = sorted(f[:-5] for f in os.listdir(suite) if f.endswith(".toml"))
    tasks = {}
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        for name, (plant, settings), law in itertools.product(names, PLANTS.items(), ["mpc", "pid"]):
            path = os.path.join(suite, name + ".toml")
            tasks[(name, plant, law)] = pool.submit(run, path, settings + [f'control.law="{law}"'])
        results = {key: f.result() for key, f in tasks.items()}
    print("| scenario | plant | MPC in window | PID in window | MPC RMS deg | PID RMS deg "
          "| MPC worst deg | PID worst deg | standing still worst deg "
          "| MPC saccades / losses | PID saccades / losses |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    wins = 0
    # Graceful beyond capacity: never further from the target than a camera
    # left where it pointed at acquisition.
    worse_than_still = {"mpc": 0, "pid": 0}
    for name, plant in itertools.product(names, PLANTS):
        m, p = results[(name, plant, "mpc")], results[(name, plant, "pid")]
        mark = lambda r: "" if r["tracking_at_end"] else " (failed)"
        wins += m["in_window"] >= p["in_window"]
        for law, r in (("mpc", m), ("pid", p)):
            worse_than_still[law] += r["max_error_deg"] > r["standing_still_max_error_deg"]
        print(f"| {name} | {plant} | {m['in_window']:.1%}{mark(m)} | {p['in_window']:.1%}{mark(p)} "
              f"| {m['rms_pursuit_error_deg']:.3f} | {p['rms_pursuit_error_deg']:.3f} "
              f"| {m['max_error_deg']:.2f} | {p['max_error_deg']:.2f} "
              f"| {m['standing_still_max_error_deg']:.2f} "
              f"| {m['saccades']} / {m['losses']} | {p['saccades']} / {p['losses']} |")
    runs = len(names) * len(PLANTS)
    print(f"\nMPC at least as long in the window on {wins} of {runs} runs")
    print(f"Further from the target than standing still: MPC on {worse_than_still['mpc']}, "
          f"PID on {worse_than_still['pid']} of {runs} runs")


def saccades(jobs):
    """Every shipped scenario (the seed's runs and the suite) on every plant
    with the MPC: how many saccades start inside K_Nmax (the saccade tables'
    domain) and how many of those reach T_set within N_max + 1 frames; how
    many reach T_set at all."""
    suite = os.path.join(ROOT, "config/tracking/suite")
    paths = [training_path(f[:-5]) for f in sorted(os.listdir(os.path.join(ROOT, "config/tracking")))
             if f.endswith(".toml")]
    paths += [os.path.join(suite, f) for f in sorted(os.listdir(suite)) if f.endswith(".toml")]
    keys = ["saccades", "saccades_from_k", "saccades_from_k_arrived", "saccades_arrived"]
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        tasks = {(path, plant): pool.submit(run, path, settings + ['control.law="mpc"'])
                 for path, (plant, settings) in itertools.product(paths, PLANTS.items())}
        results = {key: f.result() for key, f in tasks.items()}
    print("| plant | saccades | from K_Nmax | of those in T_set within N_max + 1 frames | in T_set at all |")
    print("|---|---|---|---|---|")
    for plant in PLANTS:
        n = [sum(results[(path, plant)][k] for path in paths) for k in keys]
        print(f"| {plant} | {n[0]} | {n[1]} | {n[2]} | {n[3]} |")


def seeds(jobs, count, scenarios):
    print(f"seeds 1..{count}, each scenario as it is but for its seed")
    print("| scenario | seed 1 in window | mean in window | median | range | losses (all runs) "
          "| mean RMS pursuit error deg |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in scenarios:
            with open(scenario) as f:
                text = f.read()
            if not re.search(r"^seed = \d+$", text, flags=re.M):
                sys.exit(f"{scenario}: no `seed = N` line to vary")
            paths = []
            for seed in range(1, count + 1):
                path = os.path.join(tmp, f"{os.path.basename(scenario)}.{seed}.toml")
                with open(path, "w") as f:
                    f.write(re.sub(r"^seed = \d+$", f"seed = {seed}", text, flags=re.M))
                paths.append(path)
            with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
                runs = list(pool.map(lambda p: run(p, []), paths))
            window = [r["in_window"] for r in runs]
            print(f"| {os.path.relpath(os.path.abspath(scenario), ROOT)} | {window[0]:.1%} "
                  f"| {statistics.mean(window):.1%} | {statistics.median(window):.1%} "
                  f"| {min(window):.1%} .. {max(window):.1%} | {sum(r['losses'] for r in runs)} "
                  f"| {statistics.mean(r['rms_pursuit_error_deg'] for r in runs):.3f} |")


def mpc(jobs, settings, plants, as_json):
    suite = os.path.join(ROOT, "config/tracking/suite")
    held_out = sorted(f[:-5] for f in os.listdir(suite) if f.endswith(".toml"))
    sets = {"training": [(n, training_path(n)) for n in TRAINING],
            "held-out": [(n, os.path.join(suite, n + ".toml")) for n in held_out]}
    tasks = {}
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        for which, scenarios in sets.items():
            for (name, path), plant in itertools.product(scenarios, plants):
                extra = PLANTS[plant] + ['control.law="mpc"'] + settings
                tasks[(which, name, plant)] = pool.submit(run, path, extra)
        results = {key: f.result() for key, f in tasks.items()}
    if as_json:
        print(json.dumps([{"set": k[0], "scenario": k[1], "plant": k[2], **v}
                          for k, v in results.items()], indent=1))
        return
    clamp = lambda r, mode: r.get("speed_bound_cycles", {}).get(mode, "-")
    print("settings: " + (" ".join(settings) or "(none)"))
    print("| set | scenario | plant | in window | RMS deg | losses | saccades "
          "| RMS input pos/s^2 | speed bound: pursuit / f_N / braking cycles |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (which, name, plant), r in results.items():
        mark = "" if r["tracking_at_end"] else " (failed)"
        print(f"| {which} | {name} | {plant} | {r['in_window']:.1%}{mark} "
              f"| {r['rms_pursuit_error_deg']:.3f} | {r['losses']} | {r['saccades']} "
              f"| {r['rms_pursuit_input_pos_s2']:.0f} "
              f"| {clamp(r, 'pursuit')} / {clamp(r, 'saccade_table')} / {clamp(r, 'braking')} |")
    print()
    print("| set | runs | mean in window | mean RMS deg | losses | mean RMS input pos/s^2 |")
    print("|---|---|---|---|---|---|")
    for which in sets:
        runs = [r for k, r in results.items() if k[0] == which]
        n = len(runs)
        print(f"| {which} | {n} | {sum(r['in_window'] for r in runs) / n:.1%} "
              f"| {sum(r['rms_pursuit_error_deg'] for r in runs) / n:.3f} "
              f"| {sum(r['losses'] for r in runs)} "
              f"| {sum(r['rms_pursuit_input_pos_s2'] for r in runs) / n:.0f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=["search", "compare", "saccades", "seeds", "mpc"])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=40, help="seeds")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="mpc: a setting for every run (repeatable)")
    parser.add_argument("--plant", action="append", choices=list(PLANTS), metavar="PLANT",
                        help="mpc: a plant of the grid (repeatable; default nominal)")
    parser.add_argument("--json", action="store_true", help="mpc: every run's summary as JSON")
    parser.add_argument("scenarios", nargs="*", help="seeds: the scenario files")
    args = parser.parse_intermixed_args()
    if not os.path.exists(BIN):
        sys.exit(f"no binary at {BIN}: cargo build --release first (or set CHAMELEON)")
    if args.what == "seeds":
        if not args.scenarios or args.seeds < 1:
            sys.exit("seeds: name at least one scenario file, and --seeds 1 or more")
        seeds(args.jobs, args.seeds, args.scenarios)
    elif args.scenarios:
        sys.exit(f"{args.what} takes no scenario files")
    elif args.what == "mpc":
        mpc(args.jobs, args.set, args.plant or ["nominal"], args.json)
    else:
        {"search": search, "compare": compare, "saccades": saccades}[args.what](args.jobs)


if __name__ == "__main__":
    main()
