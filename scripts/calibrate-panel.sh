#!/usr/bin/env bash
# `tracksight calibrate` against the independent PyBullet robot over a panel of robots:
# for each (mass, friction), three 60 s drives to fit on and a fourth to check on (each a
# calibration drive, scripts/calibration-drive.py, seeds 1 to 4) on flat ground, then the
# fit; prints each robot's held-out figures (the fourth drive: before -> after, 3 s median
# and 95th percentile) and whether calibrate judged it improved.
#
#   cargo build --release && pip install pybullet numpy
#   scripts/calibrate-panel.sh [OUT_DIR]
#
# PANEL="7:0.4 12:1.0" picks robots (MASS:MU), DRIVE_S the drives' length (s), EXE the
# tracksight executable, PEER the robot (default the copy in tests/peers/peer-robot/), and
# CALIBRATE_ARGS more flags for calibrate (the CI test's reduced panel sets all of them).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-$(mktemp -d)}"
peer="${PEER:-tests/peers/peer-robot/pybullet_robot.py}"
exe="${EXE:-target/release/tracksight}"
panel="${PANEL:-7:0.4 7:1.0 12:0.4 12:1.0 9.5:0.7}"
drive_s="${DRIVE_S:-60}"
read -r -a extra <<< "${CALIBRATE_ARGS:-}"
terrain=terrains/flat.terrain.json
mkdir -p "$out"
for seed in 1 2 3 4; do
  python3 scripts/calibration-drive.py --seconds "$drive_s" --seed "$seed" > "$out/drive$seed.json"
done
printf '| robot (mass, mu) | drive 4, 3 s median: before -> after | 3 s p95: before -> after | improved | fitted |\n|---|---|---|---|---|\n'
for robot in $panel; do
  mass=${robot%:*}; mu=${robot#*:}
  d="$out/m${mass}-mu${mu}"; mkdir -p "$d"
  for seed in 1 2 3 4; do
    python3 "$peer" --terrain "$terrain" --script "$out/drive$seed.json" --out "$d/drive$seed.csv" \
      --mass "$mass" --mu "$mu" --seed "$seed" > /dev/null
  done
  "$exe" calibrate --data "$d/drive1.csv@flat" "$d/drive2.csv@flat" "$d/drive3.csv@flat" \
    --held-out "$d/drive4.csv@flat" --out "$d/fitted.json" ${extra[@]+"${extra[@]}"} > "$d/report.json" 2> "$d/stderr.txt"
  python3 - "$d/report.json" "$mass" "$mu" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
c = r["check"]
cm = lambda x: "%.1f" % (100 * x)
fitted = ", ".join("%s %.3g" % (k.split(".")[-1] if not k.startswith("grip") else k.split(".", 1)[1], p["value"])
                   for k, p in sorted(r["params"].items()) if p["identified"])
print("| %s kg, %s | %s -> %s cm | %s -> %s cm | %s | %s |" % (
    sys.argv[2], sys.argv[3], cm(c["before"]["median_3s_m"]), cm(c["after"]["median_3s_m"]),
    cm(c["before"]["p95_3s_m"]), cm(c["after"]["p95_3s_m"]), r["improved"], fitted or "nothing"))
PY
done
