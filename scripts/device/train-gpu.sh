#!/usr/bin/env bash
# The network on a CUDA GPU, in one call that needs nothing built on the GPU machine:
#
#   here:    cargo build --release --features cuda -p planeforge
#   device:  bash scripts/device/train-gpu.sh      (carrying target/release/planeforge)
#
# 1. `planeforge train --bench --backend cuda`: 200 training steps of the full network
#    (12.7 M parameters) at 192×320, batch 4 and batch 32 (and batch 32 in bf16), samples/s;
# 2. bench/pytorch/planerecover_bench.py --device cuda on the same card in the same call;
# 3. a short `experiment retrain --gpu-size` (one seed, shortened streets and training).
# Every part has its own time limit, so the summary is written even when one fails. Three files
# come back in $OUT: summary.json, log.txt (every part's messages) and retrain_table.md.
# Total under 10 minutes (the parts' limits add up to 570 s): run it with timeout_s 600.
set -uo pipefail
cd "$(dirname "$0")/../.."
dest="${OUT:-/tmp/train-gpu}"
out=/tmp/train-gpu-parts
mkdir -p "$dest" "$out"
exec > >(tee -a "$dest/log.txt") 2>&1
bin="${PLANEFORGE_BIN:-target/release/planeforge}"
python="${TORCH_PYTHON:-python3}"
steps="${STEPS:-200}"

# cubecl-cuda compiles its kernels with NVRTC at run time and needs the CUDA headers.
if [ -z "${CUDA_PATH:-}" ]; then
  for d in /usr/local/cuda /opt/cuda "$(dirname "$(dirname "$(command -v nvcc 2>/dev/null || echo /x/x)")")"; do
    if [ -f "$d/include/cuda.h" ]; then export CUDA_PATH="$d"; break; fi
  done
fi
# The bindings must match the driver's CUDA version (e.g. 13000 for CUDA 13.0).
if [ -z "${CUDARC_CUDA_VERSION:-}" ]; then
  v=$(nvidia-smi 2>/dev/null | sed -n 's/.*CUDA Version: \([0-9]*\)\.\([0-9]*\).*/\1 \2/p' | head -1)
  if [ -n "$v" ]; then set -- $v; export CUDARC_CUDA_VERSION=$(( $1 * 1000 + $2 * 10 )); fi
fi
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader >"$out/gpu.txt" 2>&1
echo "gpu: $(cat "$out/gpu.txt"); CUDA_PATH=${CUDA_PATH:-unset} CUDARC_CUDA_VERSION=${CUDARC_CUDA_VERSION:-unset}"

part() { # name seconds command...: runs one part, its stdout to $out/name.json, stderr to $out/name.log
  local name=$1 secs=$2; shift 2
  local t0=$SECONDS
  timeout "$secs" "$@" >"$out/$name.json" 2>"$out/$name.log"
  local rc=$?
  echo "== $name: exit $rc after $((SECONDS - t0)) s"
  tail -c 1500 "$out/$name.log" | tr '\r' '\n' | tail -n 15
}

for b in 4 32; do
  part "burn_b$b" 110 "$bin" train --bench --backend cuda --bench-size 192x320 --batch "$b" --width 1.0 \
    --bench-steps "$steps"
  part "torch_b$b" 50 "$python" bench/pytorch/planerecover_bench.py --device cuda --batch "$b" --steps "$steps"
done
# The whole network in bf16 (burn has no mixed precision: every float at one type).
part burn_b32_bf16 80 "$bin" train --bench --backend cuda --float bf16 --bench-size 192x320 --batch 32 \
  --width 1.0 --bench-steps "$steps"
# Short enough to finish in its limit even at a few samples/s (burn-CUDA's speed is unmeasured).
part retrain 170 "$bin" experiment retrain --gpu-size --backend cuda --seeds 1 --frames-a 40 --frames-b 60 \
  --test-every 3 --pretrain-steps 300 --finetune-steps 150 --out /tmp/retrain-gpu
cp /tmp/retrain-gpu/table.md "$dest/retrain_table.md" 2>/dev/null
cat "$out/retrain.json"

"$python" - "$out" "$dest" <<'PY'
import json, os, sys
out, dest = sys.argv[1], sys.argv[2]
def last_json(name):
    try:
        lines = [l for l in open(os.path.join(out, name + ".json")) if l.strip().startswith("{")]
        return json.loads(lines[-1]) if lines else None
    except (OSError, ValueError):
        return None
s = {"gpu": open(os.path.join(out, "gpu.txt")).read().strip()}
for b in (4, 32):
    burn, torch = last_json(f"burn_b{b}"), last_json(f"torch_b{b}")
    s[f"batch_{b}"] = {
        "burn_samples_per_s": burn and burn["samples_per_s"],
        "pytorch_samples_per_s": torch and torch["samples_per_s"],
        "burn_over_pytorch": burn and torch and burn["samples_per_s"] / torch["samples_per_s"],
        "burn": burn, "pytorch": torch,
    }
bf16 = last_json("burn_b32_bf16")
s["batch_32_bf16"] = {"burn_samples_per_s": bf16 and bf16["samples_per_s"], "burn": bf16}
try:
    s["retrain_table"] = open(os.path.join(dest, "retrain_table.md")).read()
except OSError:
    s["retrain_table"] = None
json.dump(s, open(os.path.join(dest, "summary.json"), "w"), indent=1)
print(json.dumps({k: v for k, v in s.items() if k != "retrain_table"}, indent=1)[:3000])
PY
