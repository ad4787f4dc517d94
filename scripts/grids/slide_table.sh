#!/bin/bash
# The sliding half of Table I (docs/TABLE.md, "What is left to run"): the `slide` profile
# (quick's recipe at 600k env steps a run, primitives of sparse DDPG-HER for 600k-900k), six
# arms on env-1..3, seeds 0-2, seed by seed (every cell's seed 0 first, its three primitives
# before it). One worker a
# call: two calls keep two cores busy (a folder one call holds, the other waits for and then
# skips), and a single call runs beside another job. Run it from a worktree at a fixed commit:
# the code it trains with is this script's checkout, or CODE's.
#
#   . .venv/bin/activate
#   git worktree add ../wt-slide-table <commit> && ../wt-slide-table/scripts/grids/slide_table.sh
#
# Records go to ../slide-table (OUT); a later call resumes partial runs from their snapshots
# and skips finished ones. Ship finished runs from the main checkout (export, report, the
# README's quotes, a commit), once or every ten minutes:
#   scripts/grids/ship_runs.sh ../slide-table slide slide --every 10
set -euo pipefail
. "$(dirname "$0")/use_code.sh"
OUT="${OUT:-$CODE/../slide-table}"
enter_code OUT
ARMS='ddpg-her,ddpg-her-mgr,dmf2-mgr,dmf3-mgr,dmf3-mgr[dmf_critic_init=primitive],tl-mgr'
nice -n 10 python -m dmfbench grid --profile slide -o "$OUT" --tasks slide \
  --envs env-1,env-2,env-3 --seeds 3 --order seed --workers 1 --resume --methods "$ARMS" "$@"
