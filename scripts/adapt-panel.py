#!/usr/bin/env python3
"""Online adaptation against the independent PyBullet robot, over a panel of robots.

For each robot of the panel (mass, friction) and each of `--adapt on` and `--adapt off`:
starts `tracksight serve --bridge robot-ws` on flat ground and the peer robot
(`pybullet_robot.py`, the copy in tests/peers/peer-robot or --peer) linked to it, drives it through
the dashboard websocket like an operator for --seconds (random commands, v up to 0.5 m/s
and w up to 1 rad/s, each held 1.5 to 3 s and then undone by its reverse so that the robot
stays on the 6 m square), and reads the live trust figure and what adaptation learnt from
the last prediction. Then, with the robot at rest, a point turn at (0, 0.8) from rest:
how far the robot turned in 3 s and how far the live prediction at its start said it
would (with what was learnt, or without).

Prints one Markdown table and writes the raw figures as JSON (--out).

    pip install pybullet numpy websockets
    cargo build --release
    python3 scripts/adapt-panel.py --seconds 120 --out panel.json
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import random
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import websockets

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PANEL = [(7.0, 0.4), (7.0, 1.0), (12.0, 0.4), (12.0, 1.0), (9.5, 0.7)]


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def wait_health(port, timeout_s=30.0):
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with opener.open("http://127.0.0.1:%d/api/health" % port, timeout=1):
                return True
        except urllib.error.HTTPError:
            return True
        except OSError:
            time.sleep(0.2)
    return False


def commands(seconds, seed):
    """(v, w, hold_s) for `seconds`: each random command, then its reverse."""
    rng = random.Random(seed)
    out, t = [], 0.0
    while t < seconds:
        kind = rng.random()
        if kind < 0.3:
            v, w = 0.0, rng.choice([-1, 1]) * rng.uniform(0.4, 1.0)
        elif kind < 0.5:
            v, w = rng.uniform(0.2, 0.5), 0.0
        else:
            v, w = rng.uniform(0.1, 0.5), rng.choice([-1, 1]) * rng.uniform(0.2, 1.0)
        hold = rng.uniform(1.5, 3.0)
        out += [(v, w, hold), (-v, -w, hold)]
        t += 2 * hold
    return out


class Dash:
    def __init__(self, ws):
        self.ws, self.seq, self.last_pred, self.last_tel = ws, 0, None, None

    async def read(self):
        async for raw in self.ws:
            m = json.loads(raw)
            if m.get("type") == "prediction":
                self.last_pred = m
            elif m.get("type") == "telemetry":
                self.last_tel = m

    async def hold(self, v, w, seconds, hz=20.0):
        t0 = time.monotonic()
        for k in range(int(round(seconds * hz))):
            self.seq += 1
            await self.ws.send(json.dumps({"type": "cmd", "v": v, "w": w, "seq": self.seq}))
            await asyncio.sleep(max(0.0, t0 + (k + 1) / hz - time.monotonic()))


def yaw_of(m):
    return m["pose"]["yaw"]


async def drive(port, seconds, seed):
    async with websockets.connect("ws://127.0.0.1:%d/ws" % port, max_size=None) as ws:
        d = Dash(ws)
        reader = asyncio.create_task(d.read())
        await ws.send(json.dumps({"type": "take_control"}))
        while d.last_tel is None or d.last_tel.get("link") != "ok":
            await asyncio.sleep(0.1)
        for v, w, hold in commands(seconds, seed):
            await d.hold(v, w, hold)
        await d.hold(0.0, 0.0, 1.5)
        figures = {"trust": d.last_pred and d.last_pred.get("trust"),
                   "adapted": d.last_pred and d.last_pred.get("adapted")}
        # A point turn from rest: the robot's 3 s against the first prediction's.
        y0 = yaw_of(d.last_tel)
        d.last_pred = None
        task = asyncio.create_task(d.hold(0.0, 0.8, 3.0))
        while d.last_pred is None or d.last_pred["cmd"]["w"] != 0.8:
            await asyncio.sleep(0.01)
        tr = d.last_pred["trajectory"]
        at3 = min(tr, key=lambda q: abs(q["t"] - tr[0]["t"] - 3.0))
        predicted = math.atan2(math.sin(at3["yaw"] - tr[0]["yaw"]), math.cos(at3["yaw"] - tr[0]["yaw"]))
        await task
        y1 = yaw_of(d.last_tel)
        figures["point_turn"] = {
            "robot_rad": math.atan2(math.sin(y1 - y0), math.cos(y1 - y0)),
            "predicted_rad": predicted,
        }
        await d.hold(0.0, 0.0, 0.5)
        reader.cancel()
        return figures


def run_one(exe, peer, mass, mu, adapt, seconds, seed, ensemble=None):
    port, token = free_port(), "PANELTOKEN123"
    terrain = os.path.join(ROOT, "terrains", "flat.terrain.json")
    server = subprocess.Popen(
        [exe, "serve", "--bridge", "robot-ws", "--token", token, "--bind", "127.0.0.1:%d" % port,
         "--terrain", terrain, "--no-gamepad", "--adapt", adapt]
        + (["--ensemble", str(ensemble)] if ensemble else []),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    robot = None
    try:
        if not wait_health(port):
            raise RuntimeError("the server did not start")
        robot = subprocess.Popen(
            [sys.executable, peer, "--connect", "ws://127.0.0.1:%d/robot" % port, "--token", token,
             "--terrain", terrain, "--mass", str(mass), "--mu", str(mu), "--seed", str(seed)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return asyncio.run(asyncio.wait_for(drive(port, seconds, seed), seconds * 2 + 60))
    finally:
        for p in (robot, server):
            if p is not None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--exe", default=os.path.join(ROOT, "target", "release", "tracksight"))
    ap.add_argument("--peer", default=os.path.join(ROOT, "tests", "peers", "peer-robot", "pybullet_robot.py"))
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--panel", help="MASS:MU,... (default the four corners and the middle)")
    ap.add_argument("--adapt", choices=("on", "off", "both"), default="both",
                    help="serve's --adapt for each robot (both: a run of each)")
    ap.add_argument("--ensemble", type=int, help="serve's --ensemble (default serve's own)")
    ap.add_argument("--out", help="write the figures as JSON here")
    ap.add_argument("--table", help="only print the table of a JSON file --out wrote")
    a = ap.parse_args()
    if a.table:
        with open(a.table) as fh:
            return table(json.load(fh))
    panel = PANEL if not a.panel else [tuple(map(float, p.split(":"))) for p in a.panel.split(",")]
    rows = []
    for mass, mu in panel:
        for adapt in ("off", "on") if a.adapt == "both" else (a.adapt,):
            f = run_one(a.exe, a.peer, mass, mu, adapt, a.seconds, a.seed, a.ensemble)
            f.update({"mass": mass, "mu": mu, "adapt": adapt})
            rows.append(f)
            print(json.dumps(f), file=sys.stderr, flush=True)
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(rows, fh, indent=1)
    table(rows)


def table(rows):
    print("| robot (mass, mu) | adapt | 3 s median / p95 | heading median | mismatch | "
          "same predictions unadapted: median / p95 | point turn 3 s: robot / predicted | "
          "learnt turn ratio |")
    print("|---|---|---|---|---|---|---|---|")
    cm = lambda x: "%.1f" % (x * 100) if x is not None else "-"
    for f in rows:
        e = (f["trust"] or {}).get("errors") or {}
        u = (f["trust"] or {}).get("unadapted") or {}
        ad = f.get("adapted") or {}
        pt = f["point_turn"]
        print("| %g kg, %g | %s | %s / %s cm | %s | %s | %s | %.2f / %.2f rad | %s |" % (
            f["mass"], f["mu"], f["adapt"], cm(e.get("median_3s_m")), cm(e.get("p95_3s_m")),
            "%.2f rad" % e["median_3s_heading_rad"] if e.get("median_3s_heading_rad") is not None else "-",
            (f["trust"] or {}).get("mismatch"),
            "%s / %s cm" % (cm(u.get("median_3s_m")), cm(u.get("p95_3s_m"))) if u else "-",
            pt["robot_rad"], pt["predicted_rad"],
            "%.0f %%" % (ad["turn_ratio"] * 100) if ad.get("turn_ratio") is not None else "-"))


if __name__ == "__main__":
    main()
