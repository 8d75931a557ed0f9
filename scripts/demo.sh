#!/usr/bin/env bash
# Sets everything up and runs the main job on the bundled example (model_1, 17 curved
# layers): checks the shipped machine profiles, then solves the inverse kinematics of every
# waypoint on the reference BC-table machine and writes a report to out/report.txt.
# It grows into a dry-run print on the simulated board as the planner and board land.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cmake --preset release >/dev/null
cmake --build --preset release
trunnion=build/release/tools/trunnion
profile=machine_profiles/bc-table-reference.yaml
mkdir -p out

"$trunnion" profile check machine_profiles/*.yaml | tee out/profiles.txt

: > out/model_1_joints.txt
for layer in $(ls examples/model_1/waypoint | sort -n); do
  "$trunnion" kin inverse --profile "$profile" < "examples/model_1/waypoint/$layer" >> out/model_1_joints.txt
done

{
  echo "trunnion demo report: model_1 on $(basename "$profile")"
  echo
  cat out/profiles.txt
  echo
  awk '{ n++; for (k = 1; k <= 5; k++) { if (n == 1 || $k < lo[k]) lo[k] = $k; if (n == 1 || $k > hi[k]) hi[k] = $k } }
       END {
         printf "waypoints solved: %d (both inverse branches each, out/model_1_joints.txt)\n", n
         split("X Y Z B C", name, " ")
         printf "first branch joint ranges (mm, deg; C per waypoint in (-180, 180]):\n"
         for (k = 1; k <= 5; k++) printf "  %s  %10.3f .. %10.3f\n", name[k], lo[k], hi[k]
       }' out/model_1_joints.txt
} > out/report.txt
cat out/report.txt
