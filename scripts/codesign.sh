#!/usr/bin/env bash
# The main job: create .venv, install, and run a co-design with plots on built-in defaults
# (pendulum, iLQR, the paper's constant-inertia constraint, 30 iterations, Adam lr 0.03),
# plus the global check of the design optimum. Extra arguments go to `pendular codesign`.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup_env.sh
export SDL_VIDEODRIVER="${SDL_VIDEODRIVER:-dummy}"
OUT="runs/codesign-$(date +%Y%m%d-%H%M%S)"
.venv/bin/pendular codesign --check-global --out "$OUT" "$@"
echo "figures: $OUT/cost.png $OUT/design.png $OUT/poses.png $OUT/global.png $OUT/final.gif"
