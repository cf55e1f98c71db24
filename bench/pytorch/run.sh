#!/usr/bin/env bash
# Training throughput of PlaneRecover's full network on CPU, 192x320, batch 4:
# planeforge (burn, flex backend) against PyTorch running the same architecture, in one run on
# one machine. Prints one JSON line per side and one with the ratio.
#
#   bash bench/pytorch/run.sh [STEPS]
#
# torch comes from PyPI (`pip install torch`, ~5 GB with its CUDA libraries, ~2 min) into a
# virtual environment under target/ that later runs reuse.
set -euo pipefail
cd "$(dirname "$0")/../.."
steps="${1:-5}"
venv="${TORCH_VENV:-${CARGO_TARGET_DIR:-target}/torch-venv}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  echo "== installing torch into $venv" >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --progress-bar off torch numpy >&2
fi
echo "== building planeforge (release)" >&2
cargo build --release -p planeforge >&2
bin="${CARGO_TARGET_DIR:-target}/release/planeforge"
rust=$("$bin" train --bench --bench-steps "$steps" --batch 4 --width 1.0)
echo "$rust"
py=$("$venv/bin/python" bench/pytorch/planerecover_bench.py --steps "$steps" --batch 4)
echo "$py"
python3 - "$rust" "$py" <<'PY'
import json, sys
r, p = json.loads(sys.argv[1]), json.loads(sys.argv[2])
print(json.dumps({"bench": "train_step_ratio", "planeforge_samples_per_s": r["samples_per_s"],
                  "pytorch_samples_per_s": p["samples_per_s"],
                  "planeforge_over_pytorch": r["samples_per_s"] / p["samples_per_s"]}))
PY
