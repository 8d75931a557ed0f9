#!/usr/bin/env bash
# Sets everything up and runs the main job: a dry-run print of the bundled example (model_1,
# 17 curved layers, 34,114 waypoints) for the reference BC-table machine on the simulated
# Marlin board. It checks the shipped profiles, plans the job, streams the G-code to the board
# in simulated time and writes the report to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cmake --preset release >/dev/null
cmake --build --preset release
trunnion=build/release/tools/trunnion
profile=machine_profiles/bc-table-reference.yaml
mkdir -p out

"$trunnion" profile check machine_profiles/*.yaml | tee out/profiles.txt
"$trunnion" sim --profile "$profile" examples/model_1/waypoint -o out/model_1.gcode \
  --report out/dry-run --board-log out/board.log | tee out/plan.txt

{
  echo "trunnion demo report: examples/model_1 on $(basename "$profile")"
  echo
  cat out/profiles.txt
  echo
  cat out/plan.txt
  echo
  echo "G-code: out/model_1.gcode ($(wc -l < out/model_1.gcode) lines); board log: out/board.log;"
  echo "figures: out/dry-run/report.json"
  cat out/dry-run/report.json
  echo
  echo "dry-run report (open in a browser): out/dry-run/index.html"
} > out/report.txt
echo "report written to out/report.txt; dry-run report: out/dry-run/index.html"
