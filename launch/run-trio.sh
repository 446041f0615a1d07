#!/usr/bin/env bash
# Starts the three stages by hand, without the launcher: the same run id for all three, the physics
# offline with --sync-frames 1 (it waits on every frame step for the geometry), each node's log in
# OUT/logs. Stops the others when one fails, cleans the run's shared memory on exit (also on
# Ctrl-C), and exits non-zero if any node failed.
#
#   launch/run-trio.sh [SCENARIO] [OUT]        (default: scenarios/small.toml, out/trio)
#   BIN=target/debug launch/run-trio.sh        (binaries from another folder; default target/release)
#   STEPS=210 launch/run-trio.sh               (a shorter run)
set -euo pipefail

here="$(cd "$(dirname "$0")/.." && pwd)"
scenario="${1:-$here/scenarios/small.toml}"
out="${2:-$here/out/trio}"
bin="${BIN:-$here/target/release}"
run_id="trio-$$-$(date +%s)"
steps=()
if [[ -n "${STEPS:-}" ]]; then steps=(--steps "$STEPS"); fi

for b in physics-node topology-node geometry-node; do
  if [[ ! -x "$bin/$b" ]]; then
    echo "run-trio: no executable $bin/$b (build with: cargo build --release)" >&2
    exit 1
  fi
done
if [[ ! -f "$scenario" ]]; then
  echo "run-trio: no such scenario file: $scenario" >&2
  exit 1
fi
mkdir -p "$out/logs"

pids=()
names=()
cleanup() {
  local pid
  for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
  # What iceoryx2 left of the run (the launcher does the same with common::run::remove_leftovers).
  find /dev/shm /tmp/iceoryx2 -name "frac_${run_id}_*" -exec rm -rf {} + 2>/dev/null || true
}
trap cleanup EXIT
trap 'echo "run-trio: interrupted" >&2; exit 130' INT TERM

start() {
  local name="$1"; shift
  "$@" >"$out/logs/$name.log" 2>&1 &
  pids+=("$!")
  names+=("$name")
  echo "run-trio: started $name (pid $!)" >&2
}

# Consumers first, so they hold their readers when the physics publishes its first step.
start topology "$bin/topology-node" --run-id "$run_id" --summary "$out/topology.summary.json"
start geometry "$bin/geometry-node" --run-id "$run_id" --out "$out" --summary "$out/geometry.summary.json" \
  --glb --png-every 5 --mcap scene.mcap
start physics "$bin/physics-node" --scenario "$scenario" --run-id "$run_id" --sync-frames 1 \
  --summary "$out/physics.summary.json" "${steps[@]}"

status=0
remaining=${#pids[@]}
while (( remaining > 0 )); do
  if wait -n -p done_pid "${pids[@]}"; then
    code=0
  else
    code=$?
  fi
  remaining=$((remaining - 1))
  for i in "${!pids[@]}"; do
    if [[ "${pids[$i]}" == "${done_pid:-}" ]]; then
      name="${names[$i]}"
      unset 'pids[i]' 'names[i]'
      pids=("${pids[@]}")
      names=("${names[@]}")
      break
    fi
  done
  if (( code != 0 )); then
    echo "run-trio: ${name:-a node} failed with exit status $code (log: $out/logs/${name:-}.log); stopping the others" >&2
    status=$code
    break
  fi
  echo "run-trio: ${name:-a node} finished" >&2
done
exit "$status"
