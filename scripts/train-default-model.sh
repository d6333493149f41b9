#!/usr/bin/env bash
# Rebuilds assets/models/terrain-storm.json, the terrain model that ships in the binary:
# eight operator-like 180 s drives per material on each of three ground shapes, the same
# shapes under every material: level (seeds 101-108), mild (half the default site's kind of
# undulation and slope, seeds 109-116) and uneven (seeds 117-124); the default training
# parameters. Deterministic: the same build gives the same model.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/tracksight
rm -rf data/terrain/train
"$bin" terrain collect --out data/terrain/train --seconds 180 --seeds 8 --first-seed 101 --ground level > /dev/null
"$bin" terrain collect --out data/terrain/train --seconds 180 --seeds 8 --first-seed 109 --ground mild > /dev/null
"$bin" terrain collect --out data/terrain/train --seconds 180 --seeds 8 --first-seed 117 --ground uneven > /dev/null
"$bin" terrain train --data data/terrain/train/*.csv --out assets/models/terrain-storm.json
