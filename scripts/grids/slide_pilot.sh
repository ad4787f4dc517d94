#!/bin/bash
# The slide pilot (docs/TABLE.md step 6): FetchSlide's budget and primitive recipe, chosen by
# measurement. Success every 25k env steps (to 1M or 500k), seed 0, on env-1 (part *-a) and on
# p1's own variant (part *-b, the primitives' recipe), one worker a part so that two parts keep
# both cores busy. Run it from a worktree at a fixed commit (CODE, as in fair_chance.sh):
#
#   . .venv/bin/activate
#   git worktree add ../wt-slide <commit> && ../wt-slide/scripts/grids/slide_pilot.sh change-a
#
# Parts: quick-a / quick-b (quick's own recipe to 1M: env-1 ddpg-her s0 and ddpg-her-mgr s1,
# ddpg-her s1 / p1 s1); recipe-a / recipe-b (OpenAI's HER recipe where quick departs from it:
# its action penalty, a 1M buffer and three hidden layers together, to 500k); change-a /
# change-b (one of those changes at a time, and eight relabelled goals per real one, to 500k);
# sparse-b (the primitive p1 trained with sparse DDPG-HER instead of MGR, to 1M: on env-1 sparse
# DDPG-HER overtook DDPG-HER + MGR past 550k).
# Every change is a named option the run's config records. The screens stop at 500k because
# quick's recipe levels off by ~400k (0.30-0.46 from there to 1M on seed 0): a recipe that
# clears 0.5 shows it by then, at half the cost. Records go to ../slide-pilot (the quick-*
# parts, to 1M) and ../slide-screen (the 500k screens: a report compares one budget, so the two
# ship as results/slide-pilot and results/slide-screen); a later call resumes.
set -euo pipefail
. "$(dirname "$0")/use_code.sh"
OUT="${OUT:-$CODE/../slide-pilot}"
SCREEN_OUT="${SCREEN_OUT:-$CODE/../slide-screen}"
enter_code OUT SCREEN_OUT
CK=$(seq -s, 50 50 2000)  # quick's epoch is 500 env steps: checkpoint 50 = 25k, 2000 = 1M
CK_SCREEN=$(seq -s, 50 50 1000)  # to 500k
grid() { nice -n 10 python -m dmfbench grid --profile quick --tasks slide --workers 1 \
        --order seed --resume "$@"; }
g() { grid -o "$OUT" --set "checkpoints=$CK" "$@"; }
gs() { grid -o "$SCREEN_OUT" --set "checkpoints=$CK_SCREEN" "$@"; }
RECIPE='ddpg-her-mgr[action_l2=1,buffer_size=1000000,net_arch=256,256,256]'
CHANGES='ddpg-her-mgr[action_l2=1],ddpg-her-mgr[buffer_size=1000000],ddpg-her-mgr[net_arch=256,256,256],ddpg-her-mgr[n_sampled_goal=8]'
case "${1:-}" in
  quick-a) g --envs env-1 --methods ddpg-her --seeds 0,; g --envs env-1 --methods ddpg-her-mgr --seeds 1, ;;
  quick-b) g --envs env-1 --methods ddpg-her --seeds 1,; g --envs p1 --methods ddpg-her-mgr --seeds 1, ;;
  recipe-a) gs --envs env-1 --methods "$RECIPE" --seeds 0, ;;
  recipe-b) gs --envs p1 --methods "$RECIPE" --seeds 0, ;;
  change-a) gs --envs env-1 --methods "$CHANGES" --seeds 0, ;;
  change-b) gs --envs p1 --methods "$CHANGES" --seeds 0, ;;
  sparse-b) g --envs p1 --methods ddpg-her --seeds 0, ;;
  *) echo "usage: $0 quick-a|quick-b|recipe-a|recipe-b|change-a|change-b|sparse-b" >&2; exit 2 ;;
esac
