#!/usr/bin/env bash
# Re-measures the user guide's figures (docs/) that depend on the predictor (a change to the physics
# or the predictor makes them stale), into OUT (default target/predictor-figures), and
# prints a summary. About 15 minutes on 2 cores, release. Run it on an otherwise idle
# machine: the benches' wall times are part of it. Not covered: criterion pairs against
# an older build, the PyBullet timing, the live cycle (see docs/architecture.md, "Its cost").
#
#   scripts/predictor-figures.sh [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/predictor-figures}
mkdir -p "$out"
cargo build --release --quiet
bin=target/release/tracksight
fix=tests/fixtures/peer-robot
log="$out/log"
: > "$log"
step() {
  local name=$1
  shift
  local t0
  t0=$(date +%s%N)
  "$@" > "$out/$name.out" 2> "$out/$name.err"
  echo "$name $((($(date +%s%N) - t0) / 1000000)) ms" >> "$log"
}

# Benches (criterion medians in target/criterion/*/new/estimates.json).
step bench-predict cargo bench --bench predict
step bench-calibrate cargo bench --bench calibrate
step bench-traversability cargo bench --bench traversability

# Calibration against the PyBullet robot (docs/calibration.md).
for t in flat pad-vinyl moderate; do
  step "cal-$t" "$bin" calibrate --data "$fix/$t-fit.csv@$t" --held-out "$fix/$t-check.csv@$t" \
    --every 2 --max-evaluations 150 --out "$out/cal-$t.json"
done
step cal-joint "$bin" calibrate --data "$fix/flat-fit.csv@flat" "$fix/pad-vinyl-fit.csv@pad-vinyl" \
  --held-out "$fix/flat-check.csv@flat" "$fix/pad-vinyl-check.csv@pad-vinyl" \
  --every 2 --max-evaluations 150 --out "$out/cal-joint.json"
step cal-moderate-exact "$bin" calibrate --data "$fix/moderate-fit.csv@moderate" \
  --held-out "$fix/moderate-check.csv@moderate" --every 2 --max-evaluations 150 --exact-physics \
  --out "$out/cal-moderate-exact.json"
step cal-moderate-exact-live "$bin" calibrate --robot "$out/cal-moderate-exact.json" \
  --data "$fix/moderate-fit.csv@moderate" --held-out "$fix/moderate-check.csv@moderate" \
  --every 2 --max-evaluations 1 --fit separation --out "$out/unused.json"
step cal-moderate-kinematic "$bin" calibrate --data "$fix/moderate-fit.csv@moderate" \
  --held-out "$fix/moderate-check.csv@moderate" --every 2 --max-evaluations 150 \
  --fit separation,response-time,speed-gain --out "$out/cal-moderate-kinematic.json"

# Calibration against our own simulated robot.
python3 scripts/calibration-drive.py --seconds 60 --seed 5 --reach 0.8 > "$out/drive60.json"
step sim-flat60 "$bin" simulate --terrain flat --script "$out/drive60.json" --start 2,2,0 --out "$out/flat60.csv"
step cal-flat60 "$bin" calibrate --data "$out/flat60.csv@flat" --fit separation,response-time --every 2 \
  --out "$out/cal-flat60.json"
python3 scripts/calibration-drive.py --seconds 300 > "$out/drive300.json"
step sim-flat300 "$bin" simulate --terrain flat --script "$out/drive300.json" --start 2,2,0 --out "$out/flat300.csv"
step cal-flat300 "$bin" calibrate --data "$out/flat300.csv@flat" --out "$out/cal-flat300.json"

# The predictor against the simulated robot (docs/architecture.md, "On hills"): two 300 s drives per
# terrain, calibrate's before-figures.
for seed in 11 12; do
  python3 scripts/calibration-drive.py --seconds 300 --seed "$seed" > "$out/drive300-$seed.json"
  for t in moderate disaster-site; do
    step "sim-$t-$seed" "$bin" simulate --terrain "$t" --script "$out/drive300-$seed.json" --start 2,2,0 \
      --out "$out/$t-$seed.csv"
    step "vs-sim-$t-$seed" "$bin" calibrate --data "$out/$t-$seed.csv@$t" --every 2 --max-evaluations 1 \
      --fit separation --out "$out/unused.json"
  done
done

# Drives, the traversability scores on freshly labelled data, the study table.
step drive-ridge-physics "$bin" drive --terrain ridge --start 1.0,0.8,1.571 --goal 1.0,4.7 --planner physics
step drive-explore "$bin" drive --terrain disaster-site --start 2,5.5,0 --goal 12,5.5 --explore 2.5
step drive-nn "$bin" drive --terrain disaster-site --start 9.5,2.5,1.5708 --goal 9.5,9.5 --explore 2 \
  --traversability nn
step drive-nn-physics "$bin" drive --terrain disaster-site --start 9.5,2.5,1.5708 --goal 9.5,9.5 \
  --explore 2 --traversability physics
step drive-live "$bin" drive --terrain disaster-site --start 9.5,2.5,1.5708 --goal 9.5,9.5 --map live
rm -rf "$out/traversability"
step traversability-collect "$bin" traversability collect --generate 10 --samples 2000 --seed 2 \
  --out "$out/traversability"
step traversability-evaluate "$bin" traversability evaluate --data "$out/traversability"
for c in baseline warn assist; do
  rm -f "$out/study-$c.jsonl"
  step "study-$c" "$bin" study run --operator scripted --condition "$c" --trials 10 --seed 1 \
    --out "$out/study-$c.jsonl"
done
step study-report "$bin" study report "$out/study-baseline.jsonl" "$out/study-warn.jsonl" \
  "$out/study-assist.jsonl" --svg "$out/study.svg"

# The lib tests' printed figures (evaluation, envelope, slopes, turning).
step lib-tests cargo test --release --lib -- --nocapture

python3 - "$out" <<'EOF'
import json, pathlib, re, sys
out = pathlib.Path(sys.argv[1])
cm = lambda x: f"{100 * x:.1f}"
def calib(name):
    d = json.loads((out / f"{name}.out").read_text())
    ps = ", ".join(f"{k} {v['value']:.3f}" + ("" if v.get("identified", True) else " (not identified)")
                   for k, v in d["params"].items())
    print(f"{name}: {ps}")
    for part in ("check", "fit", "held_out"):
        if d.get(part):
            b, a = d[part]["before"], d[part]["after"]
            print(f"  {part:8} n {b['n']:3}  median {cm(b['median_3s_m'])} -> {cm(a['median_3s_m'])} cm"
                  f"  p95 {cm(b['p95_3s_m'])} -> {cm(a['p95_3s_m'])} cm"
                  f"  heading {b['median_3s_heading_rad']:.3f} -> {a['median_3s_heading_rad']:.3f} rad")
    print(f"  {d['evaluations']} evaluations, {d['compute_s']:.1f} s, warnings {d.get('warnings') or 'none'}")
for p in sorted(out.glob("cal-*.out")):
    calib(p.stem)
print("predictor vs simulated robot, 3 s (median / p95 cm; fit part, last quarter):")
for p in sorted(out.glob("vs-sim-*.out")):
    d = json.loads(p.read_text())
    f, h = d["fit"]["before"], d["held_out"]["before"]
    print(f"  {p.stem[7:]}: {cm(f['median_3s_m'])} / {cm(f['p95_3s_m'])}, {cm(h['median_3s_m'])} / {cm(h['p95_3s_m'])}")
for p in sorted(out.glob("drive-*.out")):
    d = json.loads(p.read_text())
    print(f"{p.stem}: reached {d['reached']}, {d['time']:.2f} s, plan {d['plan_ms']:.0f} ms,"
          f" {d['edges_simulated']} edges")
print("traversability:", (out / "traversability-evaluate.out").read_text().strip())
print((out / "study-report.err").read_text().rstrip())
lib = (out / "lib-tests.err").read_text()
pats = (r"end-point error over", r"envelope at 3 s held", r"degrees at mu", r"Coulomb:", r"^mu 0\.6: \d+ deg")
for line in lib.splitlines():
    if any(re.search(p, line) for p in pats):
        print(line[:240])
for name in ("bench-predict", "bench-calibrate", "bench-traversability"):
    for line in (out / f"{name}.out").read_text().splitlines():
        if re.match(r"^(predict 3 s on|ensemble:|calibration:|trust: one|collect:|physics ahead|seed|half)", line):
            print(line)
print("wall times:", (out / "log").read_text().replace("\n", "; "))
EOF
