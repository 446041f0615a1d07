#!/usr/bin/env python3
"""The whole trio against the physics alone: README's "The whole trio" tables, reproduced.

Each round runs, for every binary folder given (alternated, so that another tenant's load falls on
all of them alike):
  1. the physics alone: physics-node --scenario scenarios/crack-a.toml --summary S;
  2. live: launch/crack-a.toml with mode = "live", record = false, and the geometry's
     args = ["--every", "21", "--mcap", "scene.mcap"] (issue 18's configuration);
  3. offline, as shipped: launch/crack-a.toml (the topology view, 13 glb + png, recorded);
  4. the replay of that recording at full speed, with the geometry view and the scene MCAP at
     every frame: launch replay run.mcap --max-speed --with F (F: the live file, offline);
and prints the physics' steps/s, the live ratio to alone, the offline command's wall time against
alone, the replay's wall time against the 3 simulated seconds (and the launcher's own real-time
factor, counted from the replay's first message), and every stage's CPU from the summaries; then
the median and range of each figure.

    cargo build --release --workspace
    python3 docs/trio.py --rounds 3                      # target/release
    python3 docs/trio.py --rounds 3 /tmp/before /tmp/after   # A/B: folders with copies of
                                                             # launch and the node binaries

A folder must hold `physics-node` and `launch` (which finds the nodes next to itself). Output goes
to a temporary folder, removed at the end. Standard library only.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "crack-a.toml"
SHIPPED = ROOT / "launch" / "crack-a.toml"


def launch_files(tmp: Path) -> tuple[Path, Path]:
    """The live and offline launch files, with absolute paths, writing under `tmp`."""
    live = tmp / "live.toml"
    live.write_text(
        f"""[run]
scenario = "{SCENARIO}"
out = "{tmp / 'out-live'}"
mode = "live"
record = false
ready_timeout_s = 120.0
[physics]
bin = "physics-node"
[topology]
bin = "topology-node"
[geometry]
bin = "geometry-node"
args = ["--every", "21", "--mcap", "scene.mcap"]
"""
    )
    text = SHIPPED.read_text()
    text = text.replace('"../scenarios/crack-a.toml"', f'"{SCENARIO}"')
    text = text.replace('"../out/crack-a"', f'"{tmp / "out-off"}"')
    if str(SCENARIO) not in text or str(tmp / "out-off") not in text:
        sys.exit(f"{SHIPPED}: expected its scenario and out paths to be the shipped ones")
    offline = tmp / "offline.toml"
    offline.write_text(text)
    replay = tmp / "replay.toml"
    replay.write_text(live.read_text().replace('mode = "live"', 'mode = "offline"').replace(
        str(tmp / "out-live"), str(tmp / "out-replay")))
    return live, offline, replay


def run(cmd: list[str]) -> float:
    """Runs `cmd`, output discarded; its wall time in seconds (a failure stops the script)."""
    started = time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)}: exit {done.returncode}\n{done.stderr[-2000:]}")
    return wall


def nodes(summary: Path) -> dict:
    return {k: v.get("summary", {}) for k, v in json.loads(summary.read_text())["nodes"].items()}


def cpu(n: dict) -> str:
    return " ".join(f"{k} {v.get('cpu_seconds', 0):.2f}" for k, v in sorted(n.items()))


def one_round(bindir: Path, tmp: Path, live: Path, offline: Path, replay: Path) -> dict:
    alone_json = tmp / "alone.json"
    alone_wall = run([str(bindir / "physics-node"), "--scenario", str(SCENARIO),
                      "--summary", str(alone_json)])
    alone = json.loads(alone_json.read_text())
    run([str(bindir / "launch"), "run", str(live)])
    lv = nodes(tmp / "out-live" / "summary.json")
    off_wall = run([str(bindir / "launch"), "run", str(offline)])
    of = nodes(tmp / "out-off" / "summary.json")
    replay_wall = run([str(bindir / "launch"), "replay", str(tmp / "out-off" / "run.mcap"),
                       "--max-speed", "--with", str(replay), "--out", str(tmp / "out-replay")])
    rp = nodes(tmp / "out-replay" / "summary.json")
    seconds = rp["replay"]["sim_seconds"]
    r = {
        "alone steps/s": alone["steps_per_second"],
        "alone s": alone_wall,
        "live steps/s": lv["physics"]["steps_per_second"],
        "live ratio": lv["physics"]["steps_per_second"] / alone["steps_per_second"],
        "live frames": lv["geometry"].get("frames_built", 0),
        "offline s": off_wall,
        "offline ratio": off_wall / alone_wall,
        "replay s": replay_wall,
        "replay x real": seconds / replay_wall,
        "replay rtf": rp["replay"]["realtime_factor"],
    }
    print(f"  {bindir}: alone {r['alone steps/s']:.0f} steps/s ({alone_wall:.2f} s) | live "
          f"{r['live steps/s']:.0f} ({r['live ratio']:.2f} of alone, {r['live frames']} frames; "
          f"CPU {cpu(lv)}) | offline {off_wall:.2f} s ({r['offline ratio']:.2f} x; CPU {cpu(of)})"
          f" | replay {replay_wall:.2f} s ({r['replay x real']:.2f} x real time; from its first "
          f"message {r['replay rtf']:.2f}; CPU {cpu(rp)})")
    return r


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("bindirs", nargs="*", type=Path, default=[ROOT / "target" / "release"])
    a = p.parse_args()
    for d in a.bindirs:
        for b in ("physics-node", "launch", "topology-node", "geometry-node"):
            if not (d / b).is_file():
                sys.exit(f"{d}: no {b} here (build with `cargo build --release --workspace`)")
    results = {d: [] for d in a.bindirs}
    with tempfile.TemporaryDirectory(prefix="trio-") as t:
        tmp = Path(t)
        live, offline, replay = launch_files(tmp)
        for i in range(a.rounds):
            print(f"round {i + 1}")
            for d in a.bindirs:
                results[d].append(one_round(d.resolve(), tmp, live, offline, replay))
    for d, rs in results.items():
        print(f"{d}: median (range) over {len(rs)} rounds")
        for k in rs[0]:
            v = [r[k] for r in rs]
            print(f"  {k:14} {statistics.median(v):8.2f}  ({min(v):.2f}–{max(v):.2f})")


if __name__ == "__main__":
    main()
