# shellcheck shell=bash
# What every grid script does before its calls, sourced after its `set -euo pipefail`:
#
#   . "$(dirname "$0")/use_code.sh"        # CODE, the interpreter, PYTHONPATH
#   OUT="${OUT:-$CODE/../some-grid}"
#   enter_code OUT                         # OUT made and named absolutely, then cd "$CODE"
#
# - CODE is the checkout the grid trains with: the sourcing script's own (a worktree at a fixed
#   commit), or CODE's where it is set.
# - The interpreter is the one on PATH (an activated venv with dmfbench's dependencies), or
#   VENV's where it is set.
CODE="$(cd "${CODE:-$(dirname "${BASH_SOURCE[0]}")/../..}" && pwd)"
if [ -n "${VENV:-}" ]; then . "$VENV/bin/activate"; fi
export PYTHONPATH="$CODE"

# enter_code VAR...: make each folder the variables name, name it absolutely (the calls run from
# CODE, where a relative name would point elsewhere), then go to CODE. `python -m` puts the
# working directory on sys.path ahead of PYTHONPATH: started from another checkout, a grid would
# plan with that checkout's code while its workers train with CODE's.
enter_code() {
  local var
  for var in "$@"; do
    mkdir -p "${!var}"
    printf -v "$var" '%s' "$(cd "${!var}" && pwd)"
  done
  cd "$CODE"
}
