#!/bin/bash
# The science grids of docs/TABLE.md step 8, as one-worker chains (two of them keep two cores
# busy; a folder one chain holds, the other waits for and then skips). Run it from a worktree
# at a fixed commit: the code it trains with is this script's checkout, or CODE's (a worktree
# of an older commit, to continue a grid begun there).
#
#   . .venv/bin/activate
#   git worktree add ../wt-science <commit> && ../wt-science/scripts/grids/fair_chance.sh vs-tl-a
#
# Parts: screen-a / screen-b (the paper's DMF-3 + MGR against each fair-chance option on push
# env-1 / shift-ice, 5 seeds, checkpoints 0/10/25/50), control-a / control-b (TL of p1's actor
# alone, with and without the critic warm-up, on the same cells), vs-tl-a / vs-tl-b (fusion against
# transfer from the best primitive on shift-ice / shift-lemon, 5 seeds, checkpoints
# 0/10/25/50/100, seed by seed). A later call resumes where one stopped.
set -euo pipefail
. "$(dirname "$0")/use_code.sh"
# The screen's records go to ../screen, fusion-vs-TL's to ../vstl (two studies, two reports).
case "${1:-}" in vs-tl-*) OUT="${OUT:-$CODE/../vstl}" ;; *) OUT="${OUT:-$CODE/../screen}" ;; esac
enter_code OUT
g() { nice -n 10 python -m dmfbench grid --profile quick -o "$OUT" --tasks push --workers 1 \
        --order seed --resume "$@"; }
# The sixth arm's warm-up ends before the first checkpoint (5k env steps); the seventh holds the
# actor through checkpoint 25 (12.5k), to show whether a warmed critic keeps the exact start.
SCREEN='dmf3-mgr,dmf3-mgr[dmf_term_norm=layer],dmf3-mgr[dmf_terms=sum,fc],dmf3-mgr[dmf_freeze_branches=true],dmf3-mgr[dmf_head=exact],dmf3-mgr[dmf_head=exact,critic_warmup=2500],dmf3-mgr[dmf_head=exact,critic_warmup=12500]'
# Scratch, TL from p1, TL told the best primitive (p2 on the kind-(a) targets), B (p1's critic),
# DMF-3 fusing the primitives' critics too (told no primitive), the screen's best option, and its
# control (p1's actor alone with the same warm-up), which beat it on the screen's cells.
VS_TL='ddpg-her-mgr,tl-mgr,tl-mgr[tl_source=p2],dmf3-mgr[dmf_critic_init=primitive],dmf3-mgr[dmf_critic_init=fused],dmf3-mgr[dmf_head=exact,critic_warmup=12500],tl-mgr[tl_transfer=actor,critic_warmup=12500]'
# One arm a line: the commas between arms, not those inside an arm's [options].
split_arms() {
  local s="$1" cur="" c depth=0 k
  for ((k = 0; k < ${#s}; k++)); do
    c=${s:k:1}
    case $c in "[") depth=$((depth + 1)) ;; "]") depth=$((depth - 1)) ;; esac
    if [ "$c" = , ] && [ "$depth" = 0 ]; then printf '%s\n' "$cur"; cur=""; else cur+=$c; fi
  done
  printf '%s\n' "$cur"
}
case "${1:-}" in
  screen-a) g --envs env-1 --methods "$SCREEN" --seeds 5 --set checkpoints=10,25,50 ;;
  screen-b) g --envs shift-ice --methods "$SCREEN" --seeds 5 --set checkpoints=10,25,50 ;;
  # The control for the seventh arm: p1's whole actor under a fresh critic (TL of the actor
  # alone), with and without the same warm-up; does the warmed-critic DMF need DMF at all?
  control-a|control-b)
    env=env-1; [ "$1" = control-b ] && env=shift-ice
    g --envs $env --methods 'tl-mgr[tl_transfer=actor],tl-mgr[tl_transfer=actor,critic_warmup=12500]' \
      --seeds 5 --set checkpoints=10,25,50 ;;
  vs-tl-a|vs-tl-b)
    env=shift-ice; [ "$1" = vs-tl-b ] && env=shift-lemon
    # Seed by seed, so that an interrupted part leaves every arm with the same seeds.
    for seed in 0 1 2 3 4; do
      g --envs $env --methods "$VS_TL" --seeds "$seed," --set checkpoints=10,25,50,100
      # B with the best primitive's critic: its first primitive, whose critic it takes, is p2.
      g --envs $env --primitives p2,p1,p3 --methods "dmf3-mgr[dmf_critic_init=primitive]" \
        --seeds "$seed," --set checkpoints=10,25,50,100
    done ;;
  # The same runs from the other end (seeds 4 down to 0, arms in reverse): a third chain, once
  # one cell's chain is done, shares the other cell's seeds and meets its chain at most once
  # (a grid skips what is done and waits only for a run another process holds).
  vs-tl-a-rev|vs-tl-b-rev)
    env=shift-ice; [ "$1" = vs-tl-b-rev ] && env=shift-lemon
    mapfile -t arms < <(split_arms "$VS_TL")
    for seed in 4 3 2 1 0; do
      g --envs $env --primitives p2,p1,p3 --methods "dmf3-mgr[dmf_critic_init=primitive]" \
        --seeds "$seed," --set checkpoints=10,25,50,100
      for ((i = ${#arms[@]} - 1; i >= 0; i--)); do
        g --envs $env --methods "${arms[i]}" --seeds "$seed," --set checkpoints=10,25,50,100
      done
    done ;;
  *) echo "usage: $0 screen-a|screen-b|control-a|control-b|vs-tl-a|vs-tl-b|vs-tl-a-rev|vs-tl-b-rev" >&2
     exit 2 ;;
esac
