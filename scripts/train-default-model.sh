#!/usr/bin/env bash
# Rebuilds assets/models/terrain-storm.json, the terrain model that ships in the binary:
# eight operator-like 180 s drives per material on each of three ground shapes, the same
# shapes under every material: level (seeds 1-8), mild (half the default site's kind of
# undulation and slope, seeds 9-16) and uneven (seeds 17-24); the default training
# parameters. Deterministic: the same build gives the same model.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/tracksight
rm -rf data/terrain/train
"$bin" terrain collect --out data/terrain/train --seconds 180 --seeds 8 --ground level > /dev/null
"$bin" terrain collect --out data/terrain/train --seconds 180 --seeds 8 --first-seed 9 --ground mild > /dev/null
"$bin" terrain collect --out data/terrain/train --seconds 180 --seeds 8 --first-seed 17 --ground uneven > /dev/null
"$bin" terrain train --data data/terrain/train/*.csv --out assets/models/terrain-storm.json
