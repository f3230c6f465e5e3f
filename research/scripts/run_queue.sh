#!/usr/bin/env bash
# A file-backed work queue for long experiment grids on a small machine: each worker takes the first
# line of QUEUE (under a lock, so two workers never take the same line), runs it with bash, logs when it
# started and how it ended, and takes the next, until the queue is empty or removed. Start one worker
# per core; park the queue at the end of a session by moving QUEUE away (running lines finish; no new
# one starts). Every line must be resumable (sweep.py --continue), so an interrupted line is simply
# queued again.
#
#   nohup bash research/scripts/run_queue.sh runs/queue/queue.txt A > /dev/null 2>&1 &
#   nohup bash research/scripts/run_queue.sh runs/queue/queue.txt B > /dev/null 2>&1 &
#
# The log (queue.log beside QUEUE) has "start:" and "done (rc N):" lines with the worker and the time;
# each line's own output goes to QUEUE's folder as worker-<name>.out.
set -uo pipefail
queue=$(realpath "$1")
worker=$2
folder=$(dirname "$queue")
log="$folder/queue.log"

take_first_line() {
  # Prints and removes the first non-empty line of the queue; prints nothing when it is empty or gone.
  flock "$queue.lock" bash -c '
    [ -f "$1" ] || exit 0
    line=$(grep -m1 -v "^[[:space:]]*$" "$1") || exit 0
    awk -v l="$line" "!done && \$0 == l {done = 1; next} {print}" "$1" > "$1.tmp" && mv "$1.tmp" "$1"
    printf "%s\n" "$line"' _ "$queue"
}

while true; do
  line=$(take_first_line)
  [ -n "$line" ] || break
  echo "$(date -u +%FT%TZ) $worker start: $line" >> "$log"
  bash -c "$line" >> "$folder/worker-$worker.out" 2>&1
  echo "$(date -u +%FT%TZ) $worker done (rc $?): $line" >> "$log"
done
echo "$(date -u +%FT%TZ) $worker stops: the queue is empty or parked" >> "$log"
