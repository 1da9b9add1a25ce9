#!/usr/bin/env bash
# The main job, end to end on the shared data: `make demo` runs it. Outputs go to $1.
set -euo pipefail
OUT=${1:-out/demo}
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PC="$ROOT/.venv/bin/puppetcap"
DATA="${PUPPETCAP_DATA:-$ROOT/../shared/data}"
mkdir -p "$OUT"
echo "== puppetcap demo: outputs in $OUT"

echo "== 1. Motion files: a CMU clip (BVH and ASF/AMC) and a Bandai Namco clip"
"$PC" info "$DATA/cmu/bvh/10_01.bvh" --plot "$OUT/10_01-trajectories.png"
"$PC" info "$DATA/cmu/asfamc/01_01.amc" --asf "$DATA/cmu/asfamc/01.asf"
"$PC" convert "$DATA/cmu/asfamc/01_01.amc" --asf "$DATA/cmu/asfamc/01.asf" -o "$OUT/01_01-from-amc.bvh" --fps 30
"$PC" info "$OUT/01_01-from-amc.bvh" --json > "$OUT/01_01-from-amc.json"
echo "== done: see $OUT"
