#!/usr/bin/env python3
"""Writes a calibration drive script: a JSON list of [duration_s, v, w] segments for
`tracksight simulate --script` and `pybullet_robot.py --script`.

Every manoeuvre (straight, arc, turn in place, at speeds and rates of every kind an
operator uses) is followed by a short stop and then by the same manoeuvre run backwards
((-v, -w) retraces the path), so that the robot stays near where it started whatever its
physics: a drive that fits on a 4 x 4 m terrain. Deterministic for a seed.

    python3 scripts/calibration-drive.py --seconds 300 --seed 1 --reach 1.0 > drive.json
"""

import argparse
import json
import random


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=300.0, help="length of the drive (s)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--reach", type=float, default=1.0,
                    help="longest distance one manoeuvre covers (m)")
    ap.add_argument("--max-v", type=float, default=0.6)
    ap.add_argument("--max-w", type=float, default=1.0)
    ap.add_argument("--hold", default="1,3",
                    help="MIN,MAX seconds a manoeuvre is held (before --reach shortens it)")
    ap.add_argument("--in-place", type=float, default=0.25,
                    help="share of manoeuvres that turn on the spot")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    out = [[1.0, 0.0, 0.0]]
    total = 1.0
    while total < a.seconds:
        r = rng.random()
        kind = "in_place" if r < a.in_place else ("straight" if r < a.in_place + 0.25 else "arc")
        v = round(rng.uniform(0.1, a.max_v), 2)
        w = round(rng.uniform(0.15, a.max_w) * rng.choice([-1, 1]), 2)
        if kind == "straight":
            w = 0.0
        elif kind == "in_place":
            v = 0.0
        if rng.random() < 0.3:
            v = -v
        lo, hi = (float(x) for x in a.hold.split(","))
        d = round(rng.uniform(lo, hi), 1)
        if abs(v) * d > a.reach:
            d = round(a.reach / abs(v), 1)
        pause = round(rng.uniform(0.3, 1.0), 1)
        for seg in ([d, v, w], [pause, 0.0, 0.0], [d, -v, -w], [pause, 0.0, 0.0]):
            out.append(seg)
            total += seg[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
