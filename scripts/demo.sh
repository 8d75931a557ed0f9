#!/usr/bin/env bash
# Sets everything up and runs the main job on the bundled example (model_1, 17 curved
# layers, 34,114 waypoints) for the reference BC-table machine: checks the shipped profiles,
# plans the job into G-code and writes the plan's report to out/. It grows into a dry-run
# print on the simulated board as the board and the runtime land.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cmake --preset release >/dev/null
cmake --build --preset release
trunnion=build/release/tools/trunnion
profile=machine_profiles/bc-table-reference.yaml
mkdir -p out

"$trunnion" profile check machine_profiles/*.yaml | tee out/profiles.txt
"$trunnion" plan --profile "$profile" examples/model_1/waypoint -o out/model_1.gcode \
  --report out/model_1.report.json --report-dir out/dry-run | tee out/plan.txt

{
  echo "trunnion demo report: examples/model_1 on $(basename "$profile")"
  echo
  cat out/profiles.txt
  echo
  cat out/plan.txt
  echo
  echo "G-code: out/model_1.gcode ($(wc -l < out/model_1.gcode) lines); figures: out/model_1.report.json"
  cat out/model_1.report.json
  echo
  echo "dry-run report (open in a browser): out/dry-run/index.html"
} > out/report.txt
echo "report written to out/report.txt; dry-run report: out/dry-run/index.html"
