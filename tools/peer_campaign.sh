#!/bin/bash
# The end-to-end peer tests run again and again beside CPU hogs: the measure of issue 16's "20 of 20 beside a
# CPU hog". The hogs run in this script's own session, because Linux shares the CPU between sessions
# (autogroups) first: a hog in another session barely loads the tests. Everything runs at nice 19.
#
# usage: tools/peer_campaign.sh [RUNS] [HOGS] [TAG]     (defaults: 10 runs, 2 hogs, tag "peer")
#   e.g. tools/peer_campaign.sh 10 2 a & tools/peer_campaign.sh 10 2 b &    (two streams at once)
# needs a build (build/python); writes out/peer-campaign/TAG-N.log (and TAG-N.tmp, the failed run's test folders)
# and one line a run to TAG.summary
set -u
RUNS=${1:-10}; HOGS=${2:-2}; TAG=${3:-peer}
cd "$(dirname "$0")/.." || exit 2
PY=${PYTHON:-.venv/bin/python}
OUT=out/peer-campaign; mkdir -p "$OUT"
PIDS=()
for _ in $(seq 1 "$HOGS"); do nice -n 19 sh -c 'while :; do :; done' & PIDS+=($!); done
trap 'kill "${PIDS[@]}" 2>/dev/null' EXIT
SET="tests/test_mavlink_loop.py tests/test_target_relative.py
 tests/test_gimbal.py::test_mavlink_link_asks_for_and_keeps_the_gimbal_attitude_and_sends_pitchyaw
 tests/test_readme.py::test_run_on_the_demo_frames_against_the_fake_autopilot"
for i in $(seq 1 "$RUNS"); do
  s=$(date +%s)
  bt=$(mktemp -d)
  # shellcheck disable=SC2086
  PYTHONPATH=build/python nice -n 19 "$PY" -m pytest -q -p no:cacheprovider --basetemp="$bt/bt" $SET \
    > "$OUT/$TAG-$i.log" 2>&1
  rc=$?
  # a failed run keeps its tests' folders (flight logs, peer logs) beside its log, to see what happened
  if [ "$rc" = 0 ]; then rm -rf "$bt"; else rm -rf "$OUT/$TAG-$i.tmp"; mv "$bt" "$OUT/$TAG-$i.tmp"; fi
  echo "$TAG run $i rc=$rc $(( $(date +%s) - s ))s $(tail -1 "$OUT/$TAG-$i.log")" | tee -a "$OUT/$TAG.summary"
done
