#!/usr/bin/env bash
# Streams the first layers of examples/model_1 to each real firmware ("peer") that is
# already built on this machine and prints one line per peer: lines sent, refused, lost and
# the final position error. Nothing is built or fetched here; a peer whose program is not
# given is reported missing. Not part of the README's test command (it needs the peers).
#
# Peers, from the environment:
#   GRBLHAL_SIM_AC  grblHAL's Simulator (grblHAL_sim) built with the axes X Y Z A C U V
#   GRBLHAL_SIM_BC  the same with X Y Z B C U V
# Options, from the environment:
#   TRUNNION        the trunnion binary (default: build/release/tools/trunnion)
#   PEER_LAYERS     how many layers of model_1 to stream (default: 2; 0: all)
#   PEER_SPEEDUP    the Simulator's time factor, its -t (default: 0, as fast as it can)
#   PEER_STEPS      steps per unit for every axis, $100.. (default: 1000; grblHAL's own 250
#                   rounds MPos to 0.004)
#   PEER_SIM_ARGS   more options for the Simulator (default: `-r 1000`, which makes it step
#                   tick by tick: with its event skipping it stopped answering mid-job)
#   PEER_KEEP       a folder to keep each peer's job, profile and stream log in
#   PEER_REPLY_TIMEOUT  trunnion stream's --reply-timeout (default: 30 s: the Simulator
#                   falls behind real time on a loaded machine and then answers late)
#
# A new peer is a function `peer_NAME` printing its one line, listed in PEERS below.
set -u

here=$(cd "$(dirname "$0")/.." && pwd)
trunnion=${TRUNNION:-$here/build/release/tools/trunnion}
layers=${PEER_LAYERS:-2}
speedup=${PEER_SPEEDUP:-0}
sim_args=${PEER_SIM_ARGS--r 1000}
steps_per_unit=${PEER_STEPS:-1000}
work=$(mktemp -d "${TMPDIR:-/tmp}/trunnion-peers.XXXXXX")
[ -n "${PEER_KEEP:-}" ] && mkdir -p "$PEER_KEEP" && work=$(cd "$PEER_KEEP" && pwd)
started_pids=()
# Ends what this script started: each socat, and the Simulator it runs (which ignores
# SIGTERM), by the pids noted when they started.
stop_started() {
  for pid in "${started_pids[@]}"; do kill -9 "$pid" 2>/dev/null; done
  started_pids=()
}
cleanup() {
  stop_started
  [ -n "${PEER_KEEP:-}" ] || rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# The shipped profile NAME with the board speaking grblHAL (1024-byte receive buffer).
grblhal_profile() {
  sed -e 's/^  dialect: marlin$/  dialect: grblhal\n  rx_buffer_bytes: 1024/' \
    "$here/machine_profiles/$1.yaml" >"$2"
}

# model_1 planned for PROFILE into OUT, cut before layer $layers (the whole job for 0).
plan_model_1() {
  "$trunnion" plan -p "$1" -o "$2.all" "$here/examples/model_1/waypoint" >/dev/null || return 1
  if [ "$layers" = 0 ]; then
    mv "$2.all" "$2"
  else
    awk -v stop=";LAYER:$layers " 'index($0, stop) == 1 { exit } { print }' "$2.all" >"$2"
  fi
}

# Where the G-code leaves the axes LETTERS (absolute moves, G28 to 0, G92 sets).
final_position() {
  awk -v letters="$2" '
    BEGIN { n = split(letters, axis, ""); for (i = 1; i <= n; i++) at[axis[i]] = 0 }
    /^;/ { next }
    $1 == "G28" { for (i = 1; i <= n; i++) at[axis[i]] = 0; next }
    $1 == "G0" || $1 == "G1" || $1 == "G92" {
      for (w = 2; w <= NF; w++) { l = substr($w, 1, 1); if (l in at) at[l] = substr($w, 2) + 0 }
    }
    END { s = ""; for (i = 1; i <= n; i++) s = s (i > 1 ? "," : "") sprintf("%.5f", at[axis[i]]); print s }' "$1"
}

# Sends LINE to the pty on fd 3 and reads its answer lines up to ok/error (max 10 s).
grbl_command() {
  printf '%s\n' "$1" >&3
  local line
  while IFS= read -r -t 10 line <&3; do
    line=${line%$'\r'}
    case "$line" in ok | error:*) echo "$line"; return 0 ;; esac
  done
  return 1
}

# The status report once grbl is idle (polls `?` for up to 60 s).
grbl_idle_status() {
  local line deadline=$((SECONDS + 60))
  while [ $SECONDS -lt $deadline ]; do
    printf '?' >&3
    while IFS= read -r -t 1 line <&3; do
      line=${line%$'\r'}
      case "$line" in "<Idle|"*) echo "$line"; return 0 ;; "<"*) break ;; esac
    done
    sleep 0.5
  done
  return 1
}

# One grblHAL Simulator run: NAME SIMULATOR PROFILE AXES (the MPos letters).
run_grblhal() {
  local name=$1 sim=$2 profile_name=$3 axes=$4
  if [ -z "$sim" ] || [ ! -x "$sim" ]; then
    echo "$name: missing (set ${5} to a grblHAL Simulator built for ${axes})"
    return
  fi
  local dir="$work/$name" pty="$work/$name/pty"
  mkdir -p "$dir"
  grblhal_profile "$profile_name" "$dir/profile.yaml"
  if ! plan_model_1 "$dir/profile.yaml" "$dir/job.gcode"; then
    echo "$name: planning model_1 failed"
    return
  fi
  socat "PTY,raw,echo=0,link=$pty" \
    "EXEC:'$sim -n -s /dev/null -b /dev/null -e $dir/eeprom -t $speedup $sim_args',pty,raw,echo=0" &
  local socat_pid=$!
  disown "$socat_pid"  # stopped by its pid below, without the shell's job report
  started_pids+=("$socat_pid")
  for _ in $(seq 50); do [ -e "$pty" ] && break; sleep 0.1; done
  started_pids+=($(pgrep -P "$socat_pid"))
  exec 3<>"$pty"
  stty -F "$pty" raw -echo 2>/dev/null
  # The settings trunnion's connect check asks for, fast extruder axes, and the steps per
  # unit.
  local setting steps=()
  for k in 0 1 2 3 4 5 6; do steps+=("\$10$k=$steps_per_unit"); done
  for setting in $("$trunnion" stream -p "$dir/profile.yaml" --port "$pty" /dev/null 2>&1 |
    sed -n 's/.*; set \(\$[0-9]*=[0-9.]*\)$/\1/p') '$125=10000' '$126=10000' "${steps[@]}"; do
    grbl_command "$setting" >/dev/null || { echo "$name: no answer to $setting"; return; }
  done
  "$trunnion" stream -p "$dir/profile.yaml" --port "$pty" \
    --reply-timeout "${PEER_REPLY_TIMEOUT:-30}" "$dir/job.gcode" >"$dir/stream.log" 2>&1
  local summary status expected error
  summary=$(grep '^stream: [0-9]* of [0-9]* lines acknowledged' "$dir/stream.log" | tail -1)
  status=$(grbl_idle_status)
  exec 3<&-
  expected=$(final_position "$dir/job.gcode" "$axes")
  error=$(awk -v s="$status" -v e="$expected" 'BEGIN {
      sub(/.*MPos:/, "", s); sub(/\|.*/, "", s); n = split(s, m, ","); split(e, x, ",")
      if (n == 0) { print "unknown"; exit }
      worst = 0; for (i = 1; i <= n; i++) { d = m[i] - x[i]; if (d < 0) d = -d; if (d > worst) worst = d }
      printf "%.4f", worst }')
  local sent refused lost
  sent=$(sed -n 's/^stream: \([0-9]*\) of \([0-9]*\) lines acknowledged.*/\1 of \2/p' <<<"$summary")
  refused=$(sed -n 's/.*; \([0-9]*\) refused by grbl.*/\1/p' <<<"$summary")
  lost=$(sed -n 's/.* \([0-9]*\) answers lost.*/\1/p' <<<"$summary")
  echo "$name: ${sent:-?} lines acknowledged, ${refused:-?} refused, ${lost:-?} lost, final" \
    "position error ${error} (MPos ${status#*MPos:}; plan $expected)"
  grep '^stream: failed' "$dir/stream.log" | head -3 | sed "s/^/$name: /"
  stop_started
}

peer_grblhal_ac() {
  run_grblhal grblhal-ac "${GRBLHAL_SIM_AC:-}" ac-table-trt XYZACUV GRBLHAL_SIM_AC
}
peer_grblhal_bc() {
  run_grblhal grblhal-bc "${GRBLHAL_SIM_BC:-}" bc-table-reference XYZBCUV GRBLHAL_SIM_BC
}

PEERS=(peer_grblhal_ac peer_grblhal_bc)

if [ ! -x "$trunnion" ]; then
  echo "peer-tests: no trunnion at $trunnion (build it, or set TRUNNION)" >&2
  exit 1
fi
command -v socat >/dev/null || echo "peer-tests: socat is missing: grblHAL peers cannot run" >&2
# Arguments name the peers to run (grblhal_ac, grblhal_bc); none: all of them.
[ $# -gt 0 ] && PEERS=("${@/#/peer_}")
for peer in "${PEERS[@]}"; do "$peer"; done
