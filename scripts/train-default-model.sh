#!/usr/bin/env bash
# Rebuilds assets/models/terrain-storm.json, the terrain model that ships in the binary:
# four operator-like 180 s drives per material pad (seeds 1-4), the default training
# parameters. Deterministic: the same build gives the same model.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/tracksight
rm -rf data/terrain/train
"$bin" terrain collect --out data/terrain/train --seconds 180 --seeds 4 > /dev/null
"$bin" terrain train --data data/terrain/train/*.csv --out assets/models/terrain-storm.json
