#!/usr/bin/env bash
# Training throughput of PlaneRecover's full network, 192x320, batch 4: planeforge (burn) against
# PyTorch running the same architecture, in one run on one machine. Each side is timed REPEAT
# times (STEPS steps each, after two warm-up steps), alternating, and reports its best; the load
# average is printed before and after. One JSON line per timing, then one with the ratio.
#
#   bash bench/pytorch/run.sh [STEPS] [REPEAT]          # CPU (flex against PyTorch's CPU)
#   DEVICE=cuda bash bench/pytorch/run.sh 200 3         # a binary built with --features cuda
#   THREADS=1 bash bench/pytorch/run.sh 3 2             # both sides on one thread
#
# THREADS (default: every core) sets PyTorch's intra-op threads and burn's rayon pool alike. On a
# machine busy with other work a one-thread run compares the kernels more fairly: OpenMP's
# barriers suffer from oversubscribed cores far more than rayon's work stealing does. Both sides
# also report the CPU seconds (every thread) of a step; the last line has both ratios.
#
# PLANEFORGE_BIN names a prebuilt binary (nothing is built then). torch comes from PyPI
# (`pip install torch`, ~5 GB with its CUDA libraries) into a virtual environment under
# target/ (ignored by git) that later runs reuse; TORCH_PYTHON names a Python that already has it.
set -euo pipefail
cd "$(dirname "$0")/../.."
steps="${1:-5}"
repeat="${2:-3}"
device="${DEVICE:-cpu}"
batch="${BATCH:-4}"
threads="${THREADS:-$(nproc)}"
python="${TORCH_PYTHON:-}"
if [ -z "$python" ]; then
  venv="${TORCH_VENV:-${CARGO_TARGET_DIR:-target}/torch-venv}"
  if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
    echo "== installing torch into $venv" >&2
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --no-cache-dir --progress-bar off torch numpy >&2
  fi
  python="$venv/bin/python"
fi
bin="${PLANEFORGE_BIN:-}"
if [ -z "$bin" ]; then
  echo "== building planeforge (release)" >&2
  cargo build --release -p planeforge >&2
  bin="${CARGO_TARGET_DIR:-target}/release/planeforge"
fi
echo "== load average before: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
results=()
for i in $(seq "$repeat"); do
  r=$(RAYON_NUM_THREADS="$threads" "$bin" train --bench --backend "$device" --bench-steps "$steps" --batch "$batch" --width 1.0)
  echo "$r"
  p=$("$python" bench/pytorch/planerecover_bench.py --device "$device" --steps "$steps" --batch "$batch" \
    --threads "$threads")
  echo "$p"
  results+=("$r" "$p")
done
echo "== load average after: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
python3 - "$threads" "${results[@]}" <<'PY'
import json, sys
rows = [json.loads(a) for a in sys.argv[2:]]
burn = max(r["samples_per_s"] for r in rows if r["impl"] == "planeforge-burn")
torch = max(r["samples_per_s"] for r in rows if r["impl"] == "pytorch")
cpu = lambda impl: min((r.get("cpu_s_per_step") or float("inf")) for r in rows if r["impl"] == impl)
burn_cpu, torch_cpu = cpu("planeforge-burn"), cpu("pytorch")
print(json.dumps({"bench": "train_step_ratio", "runs": len(rows) // 2, "threads": int(sys.argv[1]),
                  "planeforge_samples_per_s": burn, "pytorch_samples_per_s": torch,
                  "planeforge_over_pytorch": burn / torch,
                  # Speed per CPU second (PyTorch's CPU seconds per step over burn's).
                  "planeforge_cpu_s_per_step": burn_cpu, "pytorch_cpu_s_per_step": torch_cpu,
                  "planeforge_over_pytorch_per_cpu_s": torch_cpu / burn_cpu}))
PY
