#!/usr/bin/env bash
# The byte guard: a fixed pipeline over every command that writes a result (gen, label, render,
# train for m0/static/m1/m2, posttrain, plan, eval, score), with the sha256 of every output.
# A change that claims to keep behaviour (a refactor) must reproduce SHA256SUMS byte for byte on
# the adapter that recorded it; a change that alters numbers on purpose re-records it and says
# why in its commit.
#
#   tests/byte_guard/run.sh check  [BIN]   compare against SHA256SUMS (exit 1 on any difference)
#   tests/byte_guard/run.sh record [BIN]   rewrite SHA256SUMS
#
# BIN defaults to target/release/feasibleflow (build it first: cargo build --release). The
# outputs are bit-identical run to run on one adapter, not across adapters (lavapipe's vector
# width follows the CPU), so SHA256SUMS names the adapter and CPU it was recorded on. Timings
# are the one non-deterministic column anywhere (metrics.csv's steps_per_s): it is dropped
# before hashing. About a minute on lavapipe.
set -euo pipefail
# The byte guard is the wgpu executor's (on whatever adapter wgpu picks, a software one here).
export FEASIBLEFLOW_EXECUTOR=wgpu
mode=${1:-check}
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
bin=${2:-$root/target/release/feasibleflow}
[ -x "$bin" ] || { echo "byte guard: no binary at $bin (cargo build --release)" >&2; exit 2; }
case $mode in check|record) ;; *) echo "usage: $0 check|record [BIN]" >&2; exit 2;; esac

w=$(mktemp -d)
trap 'rm -rf "$w"' EXIT
log=$w/log
ff() { echo "+ feasibleflow $*" >>"$log"; "$bin" "$@" >>"$log" 2>&1 || { cat "$log" >&2; echo "byte guard: feasibleflow $* failed" >&2; exit 1; }; }

o=$w/out
mkdir -p "$o"
ff gen --scenes 64 --seed 11 --out "$o/scenes.mcap"
# Queries: five poses per scene at steps 1, 4, 8, some off the road.
awk 'BEGIN { print "scene,step,x,y,heading";
  for (s = 0; s < 64; s++) { printf "%d,1,%.3f,0,0\n%d,4,%.3f,%.3f,0.1\n%d,8,%.3f,-1.5,-0.2\n%d,8,30,%.2f,1.0\n%d,2,-3,0,3.1\n",
    s, 2 + s % 5, s, 8 + s % 7, (s % 3) - 1, s, 15 + s % 11, s, s % 9 - 4, s } }' >"$w/queries.csv"
ff label --scenes "$o/scenes.mcap" --queries "$w/queries.csv" --out "$o/labels.csv"
ff label --cpu --scenes "$o/scenes.mcap" --queries "$w/queries.csv" --out "$o/labels-cpu.csv"
ff render --scenes "$o/scenes.mcap" --out "$o/render" --limit 2 --resolution 64
ff render --scenes "$o/scenes.mcap" --out "$o/render-strip" --limit 2 --resolution 48 --strip
for v in m0 static m1 m2; do
    ff train --preset tiny --variant $v --seed 3 --scenes "$o/scenes.mcap" --out "$o/train-$v"
done
ff posttrain --model "$o/train-m2" --scenes "$o/scenes.mcap" --out "$o/train-m3"
for v in m0 static m1 m2 m3; do
    ff plan --model "$o/train-$v" --scenes "$o/scenes.mcap" --out "$o/plan-$v.csv" --candidates "$o/cand-$v.csv"
    ff eval --model "$o/train-$v" --scenes "$o/scenes.mcap" --out "$o/eval-$v.csv"
done
ff plan --model "$o/train-m2" --scenes "$o/scenes.mcap" --select arr --out "$o/plan-m2-arr.csv"
ff eval --model "$o/train-m1" --scenes "$o/scenes.mcap" --field --steps 2 --out "$o/eval-m1-field.csv"
ff render --model "$o/train-m1" --scenes "$o/scenes.mcap" --out "$o/render-model" --limit 2 --resolution 48
ff score --scenes "$o/scenes.mcap" --planner pdm-closed --out "$o/score-pdm.csv"
ff score --scenes "$o/scenes.mcap" --planner log --metric epdms --out "$o/score-log-epdms.csv"
ff score --scenes "$o/scenes.mcap" --trajectories "$o/plan-m1.csv" --out "$o/score-m1.csv"

# metrics.csv without its one timing column (steps_per_s).
for m in "$o"/train-*/metrics.csv; do
    awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "steps_per_s") c = i }
             { out = ""; for (i = 1; i <= NF; i++) if (i != c) out = out (out == "" && i == 1 ? "" : ",") $i; print out }' \
        "$m" >"$m.notime" && mv "$m.notime" "$m"
done
# losses.png draws the same losses; it is hashed as written.
sums=$w/sums
(cd "$o" && find . -type f | LC_ALL=C sort | xargs sha256sum) >"$sums"

adapter=$("$bin" info 2>/dev/null | grep -m1 -i 'chosen' || true)
cpu=$(lscpu 2>/dev/null | sed -n 's/^Model name: *//p' | head -1)
if [ "$mode" = record ]; then
    { echo "# recorded by tests/byte_guard/run.sh record on: ${cpu:-unknown CPU}; ${adapter:-adapter unknown}"
      cat "$sums"; } >"$here/SHA256SUMS"
    echo "byte guard: recorded $(wc -l <"$sums") files into $here/SHA256SUMS"
else
    if diff <(grep -v '^#' "$here/SHA256SUMS") "$sums" >"$w/diff"; then
        echo "byte guard: all $(wc -l <"$sums") outputs identical"
    else
        echo "byte guard: outputs differ from SHA256SUMS ($(head -1 "$here/SHA256SUMS" | cut -c3-)):" >&2
        cat "$w/diff" >&2
        exit 1
    fi
fi
