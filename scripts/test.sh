#!/usr/bin/env bash
# The project's test command: lint, format check, type check (pendular_envs, agents, train), then the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup_env.sh
export SDL_VIDEODRIVER=dummy MPLBACKEND=Agg
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/python -m pytest "$@"
