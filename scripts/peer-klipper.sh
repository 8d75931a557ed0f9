#!/usr/bin/env bash
# Runs the planned model_1 job for the reference BC machine through Klipper's batch mode
# (klippy.py -i job -o serial -d dict, then parsedump.py) and prints what Klipper made of it:
# every stepper's step position at each layer end against the plan's joints, and the print
# time against the plan's estimate (docs/links.md, "Klipper").
#
#   KLIPPER_DIR=/path/to/klipper scripts/peer-klipper.sh [--record DIR]
#
# KLIPPER_DIR must be a Klipper checkout that is already set up: its out/klipper.dict built
# for the Linux-process MCU, and Python 3 with cffi, greenlet, jinja2, markupsafe and serial.
# This script never builds or fetches Klipper; it says what is missing and exits 2.
# --record DIR writes the compact extract (model_1.json) that tests/klipper_batch_test.cpp
# checks the plan against.
set -euo pipefail

here="$(cd "$(dirname "$0")/.." && pwd)"
record=""
if [[ "${1:-}" == "--record" ]]; then record="$2"; fi
python="${PYTHON:-python3}"
trunnion="${TRUNNION:-$here/build/release/tools/trunnion}"

missing() {
  echo "peer-klipper: $1" >&2
  exit 2
}
[[ -n "${KLIPPER_DIR:-}" ]] || missing "KLIPPER_DIR is not set: point it at a Klipper checkout"
[[ -f "$KLIPPER_DIR/klippy/klippy.py" ]] || missing "no klippy/klippy.py in KLIPPER_DIR=$KLIPPER_DIR"
[[ -f "$KLIPPER_DIR/out/klipper.dict" ]] ||
  missing "no out/klipper.dict in $KLIPPER_DIR: the data dictionary of a Linux-process MCU build (see Klipper's own documentation)"
"$python" -c "import cffi, greenlet, jinja2, markupsafe, serial" 2>/dev/null ||
  missing "$python lacks one of cffi, greenlet, jinja2, markupsafe, serial (Debian: python3-cffi python3-greenlet python3-jinja2 python3-markupsafe python3-serial)"
[[ -x "$trunnion" ]] || missing "no trunnion at $trunnion (set TRUNNION or build it)"

work="$(mktemp -d)"
# KEEP_WORK=1 keeps the job, klippy's log and the decoded MCU commands.
if [[ -z "${KEEP_WORK:-}" ]]; then trap 'rm -rf "$work"' EXIT; else echo "peer-klipper: work in $work"; fi
sed 's/^  dialect: marlin/  dialect: klipper/' "$here/machine_profiles/bc-table-reference.yaml" \
  >"$work/profile.yaml"
"$trunnion" plan --profile "$work/profile.yaml" "$here/examples/model_1/waypoint" \
  -o "$work/job.gcode" --report "$work/report.json" >/dev/null

# The batch job: the planned one with an output pin set at each layer boundary, so that the
# MCU commands show when each layer ended: after G28 (the reference), after the first move
# (the untimed approach; the plan's time starts there), at each later layer and at the end.
awk 'BEGIN { v = 1 }
  function mark() { print "SET_PIN PIN=trunnion_layer VALUE=" v; v = 1 - v }
  (/^;LAYER:/ && !/^;LAYER:0 /) || /^; end/ { mark() }
  { print }
  /^G28/ { mark() }
  /^G1 / && !approached { approached = 1; mark() }' "$work/job.gcode" >"$work/batch.gcode"
cat >"$work/batch.cfg" <<CFG
[include $here/examples/klipper/printer.cfg]
[output_pin trunnion_layer]
pin: gpio40
CFG

cd "$KLIPPER_DIR"
"$python" klippy/klippy.py "$work/batch.cfg" -i "$work/batch.gcode" -o "$work/out.serial" \
  -d out/klipper.dict -l "$work/klippy.log" >"$work/klippy.out" 2>&1 || {
  cat "$work/klippy.out" >&2
  tail -20 "$work/klippy.log" >&2
  echo "peer-klipper: klippy failed" >&2
  exit 1
}
if grep -q '^!!' "$work/klippy.out"; then
  grep '^!!' "$work/klippy.out" | head >&2
  echo "peer-klipper: klippy reported errors" >&2
  exit 1
fi
"$python" klippy/parsedump.py out/klipper.dict "$work/out.serial" >"$work/out.txt"
commit="$(git -C "$KLIPPER_DIR" rev-parse HEAD 2>/dev/null || cat "$KLIPPER_DIR/COMMIT" 2>/dev/null || echo unknown)"
print_time="$(sed -n 's/.*Exiting (print time \([0-9.]*\)s).*/\1/p' "$work/klippy.log" | tail -1)"
"$python" "$here/scripts/klipper_extract.py" "$here/examples/klipper/printer.cfg" "$work/out.txt" \
  gpio40 "$work/model_1.json" klipper_commit="$commit" toolhead_exit_print_time_s="$print_time"
"$python" - "$work/model_1.json" "$work/report.json" "$work/job.gcode" <<'PY'
import json, sys
extract = json.load(open(sys.argv[1]))
report = json.load(open(sys.argv[2]))
markers = extract["markers"]
# The joints as written at each layer end (absolute words, relative E), against the steps.
position = dict.fromkeys("XYZBCE", 0.0)
ends = []
for line in open(sys.argv[3]):
    if (line.startswith(";LAYER:") and not line.startswith(";LAYER:0 ")) or line.startswith("; end"):
        ends.append(dict(position))
    if line.startswith("G1 "):
        for word in line.split()[1:]:
            if word[0] == "E":
                position["E"] += float(word[1:])
            elif word[0] in position:
                position[word[0]] = float(word[1:])
letters = {"stepper_x": "X", "stepper_y": "Y", "stepper_z": "Z", "b": "B", "c": "C", "extruder": "E"}
worst = dict.fromkeys(letters, 0.0)
for end, marker in zip(ends, markers[2:]):
    for stepper, letter in letters.items():
        error = marker["steps"][stepper] - end[letter] * extract["steppers"][stepper]
        worst[stepper] = max(worst[stepper], abs(error))
start = markers[1]["time_s"]
klipper_time = extract["last_step_time_s"] - start
plan_time = report["estimated_time_s"]
print(f"klipper: {len(ends)} layer ends, worst step error "
      + ", ".join(f"{s} {e:.2f}" for s, e in worst.items()))
print(f"klipper: print time {klipper_time:.2f} s (last step, from the end of the first move) "
      f"against the plan's {plan_time:.2f} s: {klipper_time / plan_time:.4f}x")
PY
if [[ -n "$record" ]]; then
  mkdir -p "$record"
  cp "$work/model_1.json" "$record/model_1.json"
  echo "peer-klipper: recorded $record/model_1.json"
fi
