#!/bin/bash
# Ship what a grid has finished: export its complete runs (and complete primitives) into
# results/NAME, regenerate results/report/NAME from them, copy the tables the README and docs
# quote (scripts/sync_readme.py), and commit exactly those paths when anything changed. Run it
# from the repository's main checkout with its venv active; the grid itself trains from a
# worktree at a fixed commit, so shipping never changes the code a grid runs.
#
#   scripts/grids/ship_runs.sh ../slide-table slide slide               # SOURCE NAME PROFILE
#   scripts/grids/ship_runs.sh ../slide-table slide slide --every 10    # every 10 minutes
#   NO_PRIMITIVES=1 scripts/grids/ship_runs.sh ../slide-pilot slide-pilot quick
#
# A partial run is never exported (it has no final record), so a call between two checkpoints
# ships nothing new and commits nothing. The commit names the runs it adds.
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 SOURCE NAME PROFILE [--every MINUTES]" >&2
  exit 2
fi
SOURCE=$1 NAME=$2 PROFILE=$3
EVERY=0
if [ "${4:-}" = "--every" ]; then EVERY=${5:?--every needs minutes}; fi
SELF="$(cd "$(dirname "$0")" && pwd)/$(basename "$0")"
cd "$(dirname "$0")/../.."
case "$NAME" in
  */*|.*|"") echo "NAME must be one folder name under results/, got '$NAME'" >&2; exit 2 ;;
esac
[ -d "$SOURCE" ] || { echo "no results folder at $SOURCE" >&2; exit 2; }
# .gitignore keeps results/* out of git but for the shipped folders: a new one needs its lines.
for shipped in "results/$NAME/x" "results/report/$NAME/x"; do
  if git check-ignore -q "$shipped"; then
    echo "git ignores ${shipped%/x}/: add !${shipped%/x}/ to .gitignore (beside the other" \
         "shipped folders) first" >&2
    exit 2
  fi
done

ship_once() {
  local changes added flag=()
  [ -n "${NO_PRIMITIVES:-}" ] && flag=(--no-primitives)
  python -m dmfbench export -r "$SOURCE" -o "results/$NAME" --profile "$PROFILE" "${flag[@]}"
  # Only what export writes is shipped: run folders (each with its manifest), the primitives
  # and the transfer matrix. Anything else there (a report written into it by hand, say) is
  # named and left out of the commit.
  local records=() entry
  for entry in "results/$NAME"/*; do
    [ -e "$entry" ] || continue
    if [ "${entry##*/}" = primitives ] || [ "${entry##*/}" = transfer ] \
        || [ -f "$entry/manifest.json" ]; then
      records+=("$entry")
    else
      echo "ship_runs.sh: $entry is no record (no manifest.json): left out of the commit" >&2
    fi
  done
  if [ ${#records[@]} -eq 0 ] || [ -z "$(git status --porcelain -- "${records[@]}")" ]; then
    return 0
  fi
  # Each record new to git (its manifest), named by its folder: runs and primitives alike.
  changes=$(git status --porcelain --untracked-files=all -- "${records[@]}")
  added=$(echo "$changes" | sed -n "s|^?? results/$NAME/\(.*\)/manifest.json$|\1|p" \
    | sed 's|^primitives/||')
  local shipped=("${records[@]}") quoting=() sums
  # A report needs runs: finished primitives alone (a table's first jobs) ship without one, as
  # the shipped-results test expects (records and report go together).
  if find "results/$NAME" -mindepth 1 -maxdepth 1 -type d ! -name primitives ! -name transfer \
      | grep -q .; then
    python -m dmfbench report -r "results/$NAME" -o "results/report/$NAME" --profile "$PROFILE"
    shipped+=("results/report/$NAME")
    # The README and docs files whose quoted blocks the sync rewrites go in the commit (whole:
    # commit edits of your own to them first); no other file does.
    sums=$(md5sum README.md docs/*.md)
    python scripts/sync_readme.py
    while read -r file; do quoting+=("$file"); done < <(md5sum --quiet -c <(echo "$sums") \
      2>/dev/null | sed -n 's/: FAILED$//p')
  fi
  # The subject names the new runs; a round with none names what else changed (a transfer
  # matrix measured anew, say), never "0 more finished".
  local subject
  if [ -n "$added" ]; then
    subject="$(echo "$added" | wc -w) more finished ($PROFILE profile, from $SOURCE): $(echo $added)"
  else
    subject="$(echo "$changes" | sed -n "s|^.. results/$NAME/\([^/]*\).*|\1|p" | sort -u \
      | paste -sd ' ') updated ($PROFILE profile, from $SOURCE)"
  fi
  git add -- "${shipped[@]}" "${quoting[@]}"
  git commit -q -m "results/$NAME: $subject" -- "${shipped[@]}" "${quoting[@]}"
  git log --oneline -1
}

if [ "$EVERY" -le 0 ]; then
  ship_once
  exit 0
fi
# Each round in a process of its own, so that one that fails (an export while the checkout's
# code is being edited, a git lock) is reported and the next round still comes.
while true; do
  "$SELF" "$SOURCE" "$NAME" "$PROFILE" || \
    echo "ship_runs.sh: this round failed (above); the next in $EVERY minutes" >&2
  sleep $((EVERY * 60))
done
