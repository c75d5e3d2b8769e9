#!/bin/sh
# Draws every kind of plot the tools make, as SVG, and renders each to PNG in
# docs/ (rsvg-convert, Debian package librsvg2-bin): what the README shows.
# Usage: scripts/render-plots.sh   (from the repository's root)
set -eu
command -v rsvg-convert >/dev/null || {
    echo "rsvg-convert is missing: apt-get install librsvg2-bin" >&2
    exit 1
}
# CHAMELEON=path: a binary already built.
bin=${CHAMELEON:-target/debug/chameleon}
[ -n "${CHAMELEON:-}" ] || cargo build --quiet --bin chameleon
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export SOURCE_DATE_EPOCH=1800000000
png() { rsvg-convert --background-color=white "$work/$1.svg" -o "docs/$1.png"; echo "docs/$1.png"; }

# chameleon plot: the default run, from its MCAP recording (JSON lines draw the same).
"$bin" run --duration 60 --record "$work/run.mcap" >/dev/null
"$bin" plot --record "$work/run.mcap" --out "$work/plot-default-run.svg" >/dev/null
png plot-default-run

# chameleon sim --plot: Fig. 7.5 (sinusoid), Fig. 7.6 (constant acceleration), the whole story.
for scenario in sinusoid_1.0hz constant_accel_300 whole_story; do
    "$bin" sim --scenario "config/tracking/$scenario.toml" --plot "$work/sim-$scenario.svg" >/dev/null
    png "sim-$scenario"
done
# The README's two tracking figures stay SVG as well.
cp "$work/sim-sinusoid_1.0hz.svg" docs/sinusoid_1.0hz.svg
cp "$work/sim-constant_accel_300.svg" docs/constant_accel_300.svg

# chameleon plan --plot: Fig. 7.2 (two cameras), 7.3 (four cameras), 7.4 (the hemisphere),
# 60 steps with no target (a found target ends the run).
for scenario in scan_1d_two_cameras scan_1d_four_cameras scan_2d_hemisphere; do
    "$bin" plan --scenario "config/$scenario.toml" --steps 60 --no-target --plot "$work/plan-$scenario.svg" >/dev/null
    png "plan-$scenario"
done

# chameleon tables plot: Fig. 6.3 (the pursuit partition) and a saccade table.
"$bin" tables plot --table mpc_tables/pursuit-*.json --fix 2=0 --out "$work/tables-pursuit.svg" >/dev/null
png tables-pursuit
"$bin" tables plot --table mpc_tables/saccade_n2-*.json --fix 2=0 --out "$work/tables-saccade-n2.svg" >/dev/null
png tables-saccade-n2
"$bin" tables plot --table mpc_tables/double_integrator_lqr.json --out "$work/tables-double-integrator.svg" >/dev/null
png tables-double-integrator
