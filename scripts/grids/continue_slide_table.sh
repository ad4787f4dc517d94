#!/bin/bash
# Continue the sliding Table I on this machine, in one command from the main checkout with its
# venv active (docs/TABLE.md, "Running the table"): the worktrees at the table's fixed commits
# if they are missing, the shipped records copied into the table's folder where it lacks them
# (the grid skips every finished run and primitive and resumes partial ones from their
# snapshots), two one-worker calls of slide_table.sh (one a core), and the ship loop beside them.
#
#   . .venv/bin/activate && scripts/grids/continue_slide_table.sh
#
# Two code versions, one a compared set (every arm on every target at one seed):
# - seed 0 trains with e9037d0's code (the slide profile of 1fea17b; `learner=auto` there is
#   the compiled learner), which trained its first eleven runs;
# - seeds 1 and 2 train with 64f62a9's, where `auto` is the JAX learner (~1.2x the compiled
#   one's env steps/s on DMF-3 and DDPG, docs/PERFORMANCE.md). 64f62a9 with `learner=compiled`
#   trains byte for byte what e9037d0 does (`benchmarks/same_results.py --ref e9037d0 --set
#   learner=compiled --set net_arch=256,256 --set batch_size=256`: 6/6 methods identical), so
#   the learner is the one difference, and its learning check shows none (docs/PERFORMANCE.md).
# The run keys are the same in both versions (`auto` is left out of them), so both share the
# table's folder, and every record names the code and the learner that trained it.
#
# Each call runs from its worktree: `python -m` puts the working directory on sys.path ahead
# of PYTHONPATH, so a call started here would plan with this checkout's code while its
# workers train with the worktree's (a config field this checkout added then fails every job).
# Each call is started in a session of its own (setsid: it outlives the terminal) at nice 19,
# with its autogroup at 19 too: where the kernel schedules by autogroup, nice alone orders
# processes only within one, and a call in its own autogroup would take a full share of the
# cores from tests and measurements. Logs: $OUT/chain-a.log, chain-b.log, ship.log. Stop them
# all with: pkill -f "grid --profile slide -o $OUT"; pkill -f "ship_runs.sh $OUT".
set -euo pipefail
cd "$(dirname "$0")/../.."
COMMIT=e9037d0   # seed 0's training code (the slide profile of 1fea17b)
COMMIT2=64f62a9  # seeds 1-2's: the same, with `learner=auto` the JAX learner
CODE=${CODE:-../wt-slide-600}
CODE2=${CODE2:-../wt-slide-s12}
OUT=${OUT:-../slide-table}
command -v python >/dev/null && python -c "import dmfbench" 2>/dev/null || {
  echo "activate the venv with dmfbench's dependencies first (. .venv/bin/activate)" >&2
  exit 2
}
# Without the extra, `auto` at 64f62a9 would be the compiled learner: seeds 1-2 would mix.
python -c "import jax" 2>/dev/null || {
  echo "seeds 1-2 of the table train with the JAX learner: install the jax extra first" \
       "(pip install -e '.[jax]')" >&2
  exit 2
}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)  # as the calls' command lines name it
if pgrep -f "grid --profile slide -o $OUT " >/dev/null; then
  echo "the table's calls already run here (pgrep -af 'grid --profile slide'); nothing started" >&2
  exit 2
fi
for pair in "$CODE $COMMIT" "$CODE2 $COMMIT2"; do
  set -- $pair
  if [ ! -d "$1" ]; then
    git worktree add --detach "$1" "$2"
  fi
  [ "$(git -C "$1" rev-parse --short=7 HEAD)" = "$2" ] || {
    echo "$1 is at $(git -C "$1" rev-parse --short=7 HEAD), not the table's $2" >&2
    exit 2
  }
done
if [ -d results/slide ]; then
  cp -rn results/slide/. "$OUT"/  # what is shipped, where the table's folder lacks it
fi
CODE=$(cd "$CODE" && pwd) CODE2=$(cd "$CODE2" && pwd) VENV=${VIRTUAL_ENV:?no venv is active}
# Call a trains what is left of seed 0, then joins call b on seeds 1-2. Two calls on seed 0
# would leave one core idle at its end (a grid waits for a job another call holds, and the
# last seed-0 run takes hours), while call b on seeds 1-2 from the start keeps both busy.
PHASE1='(cd "$0" && CODE="$0" OUT="$2" VENV="$3" nice -n 19 "$0/scripts/grids/slide_table.sh" \
  --seeds 0,); '  # `;`: a failed job of seed 0 leaves the core to seeds 1-2; a rerun retries it
for core in a b; do
  [ "$core" = a ] && first=$PHASE1 || first=
  setsid nohup bash -c 'echo 19 > /proc/self/autogroup 2>/dev/null || true
    '"$first"'cd "$1" && CODE="$1" OUT="$2" VENV="$3" exec nice -n 19 \
      "$1/scripts/grids/slide_table.sh" --seeds 1-2' \
    "$CODE" "$CODE2" "$OUT" "$VENV" >> "$OUT/chain-$core.log" 2>&1 < /dev/null &
  sleep 20  # the first call writes its plan; the second adds its own beside it
done
if ! pgrep -f "ship_runs.sh $OUT " >/dev/null; then
  nohup scripts/grids/ship_runs.sh "$OUT" slide slide --every 10 >> "$OUT/ship.log" 2>&1 \
    < /dev/null &
fi
echo "two calls of the sliding Table I (seed 0 at $COMMIT, then seeds 1-2 at $COMMIT2) and the" \
     "ship loop started; logs in $OUT"
