#!/bin/sh
# Copies an ablation folder's small outputs (no checkpoints) into results/NAME/:
#   results/collect.sh ABLATION_DIR results/NAME
set -eu
src=$1; dst=$2
mkdir -p "$dst"
for f in results.md ablation.toml baselines.csv pdms.png; do
  if [ -f "$src/$f" ]; then cp "$src/$f" "$dst/"; fi
done
for run in "$src"/*/; do
  # Finished runs only: a run is finished once it has been tested (eval.csv).
  name=$(basename "$run"); [ -f "$run/eval.csv" ] || continue
  mkdir -p "$dst/$name"
  for f in config.toml identity.toml metrics.csv eval.csv selectors.csv ranker.csv field.csv timing.csv probe.csv; do
    if [ -f "$run/$f" ]; then cp "$run/$f" "$dst/$name/"; fi
  done
done
