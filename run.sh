#!/usr/bin/env bash
# One entry point for the quick start: sets the machine up on first use, then
#   ./run.sh mission [ARGS]   one simulated ATLAS mission end to end, prints the summary
#   ./run.sh test [ARGS]      the test suite
#   ./run.sh atlas-flow ARGS  any atlas-flow command inside the project's environment
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/bootstrap.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}" HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
cmd="${1:-mission}"; shift || true
case "$cmd" in
  mission) exec .venv/bin/atlas-flow mission graphs/sim_indoor.yaml "$@" ;;
  test)    exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@" ;;
  atlas-flow) exec .venv/bin/atlas-flow "$@" ;;
  *) echo "usage: ./run.sh mission|test|atlas-flow ..." >&2; exit 2 ;;
esac
