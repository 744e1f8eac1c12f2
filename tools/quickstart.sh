#!/usr/bin/env bash
# The main job on the embedded default: set up, record one shape, train M2 (coupling α) and BC,
# roll both out in every scenario, print the comparison table and write a Rerun recording.
# Usage: bash tools/quickstart.sh [SHAPE]   (default Angle; outputs under outputs/quickstart/)
set -euo pipefail
cd "$(dirname "$0")/.."
shape="${1:-Angle}"
out="outputs/quickstart"
export RERUN_TELEMETRY_ENABLED=false MUJOCO_GL=egl
bash tools/setup.sh
bin=.venv/bin
$bin/record-demos --shape "$shape" --out "$out/demos" --rrd "$out/demos.rrd"
$bin/train-policy --demos "$out/demos" --shape "$shape" --method m2 --alpha coupling \
    --out "$out/runs/m2_coupling" --overwrite
$bin/train-policy --demos "$out/demos" --shape "$shape" --method bc \
    --out "$out/runs/bc" --overwrite
$bin/rollout-policy "$out/runs/m2_coupling" "$out/runs/bc" --demos "$out/demos" \
    --out "$out/eval" --rrd "$out/eval/rollouts.rrd" --overwrite
echo
echo "Scores: $out/eval/metrics.json, comparison: $out/eval/comparison.json"
echo "Open the recording with: $bin/rerun $out/eval/rollouts.rrd"
