#!/bin/bash
# Continue the sliding Table I on this machine, in one command from the main checkout with its
# venv active (docs/TABLE.md, "Running the table"): the worktree at the table's fixed commit if
# it is missing, the shipped records copied into the table's folder where it lacks them (the
# grid skips every finished run and primitive and resumes partial ones from their snapshots),
# two one-worker calls of slide_table.sh (one a core), and the ship loop beside them.
#
#   . .venv/bin/activate && scripts/grids/continue_slide_table.sh
#
# Each call runs from the worktree: `python -m` puts the working directory on sys.path ahead
# of PYTHONPATH, so a call started here would plan with this checkout's code while its
# workers train with the worktree's (a config field this checkout added then fails every job).
# Each call is started in a session of its own (setsid: it outlives the terminal) at nice 19,
# with its autogroup at 19 too: where the kernel schedules by autogroup, nice alone orders
# processes only within one, and a call in its own autogroup would take a full share of the
# cores from tests and measurements. Logs: $OUT/chain-a.log, chain-b.log, ship.log. Stop them
# all with: pkill -f "grid --profile slide -o $OUT"; pkill -f "ship_runs.sh $OUT".
set -euo pipefail
cd "$(dirname "$0")/../.."
COMMIT=e9037d0  # the training code of every run in the table (the slide profile of 1fea17b)
CODE=${CODE:-../wt-slide-600}
OUT=${OUT:-../slide-table}
command -v python >/dev/null && python -c "import dmfbench" 2>/dev/null || {
  echo "activate the venv with dmfbench's dependencies first (. .venv/bin/activate)" >&2
  exit 2
}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)  # as the calls' command lines name it
if pgrep -f "grid --profile slide -o $OUT " >/dev/null; then
  echo "the table's calls already run here (pgrep -af 'grid --profile slide'); nothing started" >&2
  exit 2
fi
if [ ! -d "$CODE" ]; then
  git worktree add --detach "$CODE" "$COMMIT"
fi
[ "$(git -C "$CODE" rev-parse --short=7 HEAD)" = "$COMMIT" ] || {
  echo "$CODE is at $(git -C "$CODE" rev-parse --short=7 HEAD), not the table's $COMMIT" >&2
  exit 2
}
if [ -d results/slide ]; then
  cp -rn results/slide/. "$OUT"/  # what is shipped, where the table's folder lacks it
fi
CODE=$(cd "$CODE" && pwd) VENV=${VIRTUAL_ENV:?no venv is active}
for core in a b; do
  setsid nohup bash -c 'echo 19 > /proc/self/autogroup 2>/dev/null || true
    cd "$0" && CODE="$0" OUT="$1" VENV="$2" exec nice -n 19 "$0/scripts/grids/slide_table.sh"' \
    "$CODE" "$OUT" "$VENV" >> "$OUT/chain-$core.log" 2>&1 < /dev/null &
  sleep 20  # the first call writes the plan; the second reads it and takes the next job
done
if ! pgrep -f "ship_runs.sh $OUT " >/dev/null; then
  nohup scripts/grids/ship_runs.sh "$OUT" slide slide --every 10 >> "$OUT/ship.log" 2>&1 \
    < /dev/null &
fi
echo "two calls of the sliding Table I and the ship loop started; logs in $OUT"
