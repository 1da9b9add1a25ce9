#!/usr/bin/env bash
# The main job, end to end on the shared data (`make demo`). Outputs go to $1 (default out/demo).
#
#   motion files -> the puppet -> virtual studio video -> tracking -> motion database
#   -> search with the puppet's performance -> retarget onto a character -> preview
#   -> the live studio in a browser (fake camera)
set -euo pipefail
OUT=${1:-out/demo}
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PC="$ROOT/.venv/bin/puppetcap"
DATA="${PUPPETCAP_DATA:-$ROOT/../shared/data}"
mkdir -p "$OUT"
step() { printf '\n\033[1m== %s\033[0m\n' "$*"; }

step "1. Motion files: a CMU clip (BVH and ASF/AMC) and a Bandai Namco clip"
"$PC" info "$DATA/cmu/bvh/10_01.bvh" --plot "$OUT/10_01-trajectories.png"
"$PC" info "$DATA/cmu/asfamc/01_01.amc" --asf "$DATA/cmu/asfamc/01.asf"
"$PC" convert "$DATA/cmu/asfamc/01_01.amc" --asf "$DATA/cmu/asfamc/01.asf" \
    -o "$OUT/01_01-from-amc.bvh" --fps 30
"$PC" info "$DATA/bandai/dataset-1/data/dataset-1_kick_normal_001.bvh" --json > "$OUT/bandai-kick-info.json"

step "2. The puppet: the humanoid-10 rig and its printable markers"
"$PC" rig show humanoid-10 -o "$OUT/humanoid-10.png"
"$PC" markers --rig humanoid-10 -o "$OUT/markers.pdf"
"$PC" markers --charuco -o "$OUT/charuco-board.pdf"

step "3. Virtual studio: the puppet performs a soccer kick (CMU 11_01, ASF/AMC) in front of a webcam"
"$PC" simulate "$DATA/cmu/asfamc/11_01.amc" --rig humanoid-10 -o "$OUT/kick.mp4" \
    --size 640x480 --fps 30 --seed 1 --ground-truth "$OUT/kick-gt.json"

step "4. Tracking: markers -> joint angles (observed / inferred / predicted / unknown)"
"$PC" track "$OUT/kick.mp4" --rig humanoid-10 -o "$OUT/kick-track.json" --preview "$OUT/kick-preview.mp4"

step "5. Motion database: the shared CMU BVH and Bandai Namco clips (not 11_01), indexed by the joints that move"
"$PC" db build "$DATA/cmu/bvh" "$DATA/bandai/dataset-1/data" -o "$OUT/db" --rig humanoid-10 --fps 30
"$PC" db info "$OUT/db"

step "6. Search: the tracked performance against the database (DTW, top 5)"
"$PC" search "$OUT/kick-track.json" --db "$OUT/db" --mode continuous --top 5 --plot "$OUT/search-match.png"
"$PC" search "$OUT/kick-track.json" --db "$OUT/db" --mode continuous --top 5 --json > "$OUT/search.json"
BEST=$("$ROOT/.venv/bin/python" - "$OUT/search.json" <<'PY'
import json, sys
best = json.load(open(sys.argv[1]))[0]
print(f"{best['motion_id']}:{best['frames'][0]}-{best['frames'][1]}")
PY
)
echo "best match: $BEST"

step "7. Retarget the chosen motion onto Xbot at the puppet's tempo, and preview it"
"$PC" retarget "$BEST" --db "$OUT/db" --to "$DATA/models/Xbot.glb" -o "$OUT/xbot-best.glb" \
    --timing "$OUT/kick-track.json"
"$PC" render "$OUT/xbot-best.glb" -o "$OUT/xbot-best.mp4" --size 640x480
"$PC" render "$OUT/xbot-best.glb" -o "$OUT/xbot-best-sheet.png" --sheet 8 --size 240x240

step "7b. The same motion as FBX for Unity, Unreal or Maya (Blender's own exporter, the fbx extra)"
"$PC" retarget "$BEST" --db "$OUT/db" --to "$DATA/models/Xbot.glb" -o "$OUT/xbot-best.fbx" \
    --timing "$OUT/kick-track.json"

step "8. The same kick on each shared character"
for model in RobotExpressive Michelle; do
    "$PC" retarget "$DATA/cmu/bvh/10_01.bvh" --to "$DATA/models/$model.glb" -o "$OUT/$model-kick.glb" --fps 30
    "$PC" render "$OUT/$model-kick.glb" -o "$OUT/$model-kick-sheet.png" --sheet 8 --size 240x240
done

step "9. The studio: its page in headless Chromium, the camera fed the virtual studio's kick"
# A real server and browser: live markers and joints, a 4 s take, Find, the kick played on the
# mannequin, GLB and BVH exported; screenshots in $OUT/studio (open one: studio-3-use.png).
"$ROOT/.venv/bin/python" "$ROOT/scripts/studio_browser.py" --db "$OUT/db" --out "$OUT/studio" \
    --data "$DATA"

step "done: outputs in $OUT"
ls -1 "$OUT"
