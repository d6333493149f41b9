#!/usr/bin/env bash
# Rebuilds assets/models/traversability-storm.tsnn, the traversability network (seed 4.6)
# that ships in the binary, and prints its scores on the held-out terrains.
#
# Training: 20,000 physics-labelled samples, 10,000 each from collection seeds 1 and 3 (the
# built-in disaster-site, moderate, ridge and rough terrains plus 10 generated terrains per
# seed). Validation (early stopping, the threshold): 2,000 samples on the 10 terrains of
# seed 5. Held out, never used to choose anything: 2,000 samples on the 10 terrains of
# seed 2. The half-resolution network, mirrored samples, the threshold that keeps 93 % of
# the validation set's traversable samples. Deterministic: the same build gives the same
# model (about 25 minutes on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/tracksight
data=data/traversability
mkdir -p "$data"
builtin=disaster-site,moderate,ridge,rough
"$bin" traversability collect --terrain "$builtin" --generate 10 --samples 10000 --seed 1 --out "$data/train1"
"$bin" traversability collect --terrain "$builtin" --generate 10 --samples 10000 --seed 3 --out "$data/train3"
"$bin" traversability collect --generate 10 --samples 2000 --seed 5 --out "$data/validation"
"$bin" traversability collect --generate 10 --samples 2000 --seed 2 --out "$data/test"
"$bin" traversability train --data "$data/train1" "$data/train3" --validation-data "$data/validation" \
  --arch half --min-tpr 0.93 --out assets/models/traversability-storm.tsnn
"$bin" traversability evaluate --data "$data/test"
