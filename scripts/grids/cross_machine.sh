#!/bin/bash
# Three shipped push cells retrained on another machine (docs/TABLE.md step 9): env-1's
# ddpg-her-mgr, tl-mgr and B (dmf3-mgr with p1's critic), seeds 0-2, the eager learner that made
# the shipped records, from the shipped primitives. Then
#   dmfbench compare "tl-mgr[learner=eager]" tl-mgr -r OUT --reference-results results/quick
# says, per checkpoint, how many seeds came out identical and whether the rerun's mean lies
# inside the shipped 95% interval. Two parts, one worker each, so both cores stay busy:
#
#   . .venv/bin/activate
#   git worktree add ../wt-xm <commit> && ../wt-xm/scripts/grids/cross_machine.sh a
set -euo pipefail
. "$(dirname "$0")/use_code.sh"
OUT="${OUT:-$CODE/../xm}"
enter_code OUT
[ -d "$OUT/primitives" ] || cp -r "$CODE/results/quick/primitives" "$OUT/"
g() { nice -n 10 python -m dmfbench grid --profile quick -o "$OUT" --tasks push --envs env-1 \
        --workers 1 --order seed --resume --set learner=eager "$@"; }
B='dmf3-mgr[dmf_critic_init=primitive]'
case "${1:-}" in
  a) g --methods ddpg-her-mgr --seeds 3; g --methods "$B" --seeds 0,2 ;;
  b) g --methods tl-mgr --seeds 3; g --methods "$B" --seeds 1, ;;
  *) echo "usage: $0 a|b" >&2; exit 2 ;;
esac
