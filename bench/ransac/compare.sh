#!/usr/bin/env bash
# RANSAC plane fit on 200k points: planeforge vs Open3D segment_plane, same file, same 2 cm
# threshold, one timed run each (after one warm-up each). Prints the three JSON lines and a summary
# line with the CPU-time ratios and the F1 of each.
#
#   bench/ransac/compare.sh [DATA_DIR]
#
# DATA_DIR (default target/bench-ransac) receives points_200000.npy, inliers_200000.npy and
# plane_200000.json from ../shared/bench/plane_anchors.py (numpy only) unless they are there.
# Environment: PYTHON = an interpreter with open3d (pip install open3d; on Debian the wheel also
# needs apt-get install libusb-1.0-0), default python3; PLANEFORGE = the binary, default: built
# here with cargo build --release.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
anchors="$root/../shared/bench/plane_anchors.py"
data="${1:-$root/target/bench-ransac}"
py="${PYTHON:-python3}"
n=200000
if [ ! -f "$data/points_$n.npy" ]; then
  python3 "$anchors" --points "$n" --no-depth --dump-dir "$data" --no-time >&2
fi
pf="${PLANEFORGE:-}"
if [ -z "$pf" ]; then
  (cd "$root" && cargo build --release -q -p planeforge)
  pf="${CARGO_TARGET_DIR:-$root/target}/release/planeforge"
fi
ours="$("$pf" bench ransac --points "$data/points_$n.npy" --threshold 0.02 --repeat 1)"
o3d="$("$py" "$anchors" --time-file "$data/points_$n.npy" --thresh 0.02 --iters 1000 --runs 1)"
echo "$ours"
echo "$o3d"
python3 - "$ours" "$o3d" <<'PY'
import json, sys
ours = json.loads(sys.argv[1])
o3d = {m["mode"]: m for m in map(json.loads, sys.argv[2].splitlines())}
out = {"n": ours["n"], "thresh": ours["thresh"], "planeforge_cpu_ms": ours["cpu_ms"], "planeforge_f1": ours.get("f1")}
for mode, m in o3d.items():
    out[f"open3d_{mode}_cpu_ms"] = m["cpu_ms"]
    out[f"open3d_{mode}_f1"] = m.get("f1")
    out[f"cpu_ratio_vs_open3d_{mode}"] = round(m["cpu_ms"] / ours["cpu_ms"], 1) if ours["cpu_ms"] > 0 else None
print(json.dumps(out))
PY
