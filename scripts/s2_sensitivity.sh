#!/usr/bin/env bash
# S2's d_s(t) against mu1, mu2, I0 and eta_max, each +-10 % with the others as shipped
# (docs/validation.md, S2), at l0 = 2.5 cm: 9 runs of the 120 s (each about 23 min alone on one
# core), judged as `wcmps validate seawall_scour` judges a run (d_s at 40, 80, 120 s in
# OUT/results.csv as metrics.*), e.g.
#   scripts/s2_sensitivity.sh runs/s2_sensitivity
# Interrupted, the same command goes on from the runs' checkpoints. Extra arguments go to
# `wcmps sweep` (e.g. --workers 1).
set -euo pipefail
out=$1; shift
wcmps sweep cases/seawall_scour.toml -o "$out" --one-at-a-time \
  --set particles.l0=0.025 --set "domain.min=[-0.45,-0.55]" --set "domain.max=[2.25,0.55]" \
  --grid materials.sediment.mu1=0.54,0.66 --grid materials.sediment.mu2=0.63,0.77 \
  --grid materials.sediment.i0=0.675,0.825 --grid materials.sediment.eta_max=90.0,110.0 "$@"
