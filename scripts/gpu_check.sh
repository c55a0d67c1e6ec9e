#!/usr/bin/env bash
# The GPU check of issue 19, on a lent machine after scripts/gpu_stage.sh's parts have been
# carried: `ams bench sim --backend warp --device cuda` at 1,024 / 4,096 / 8,192 worlds and
# a 5-minute `ams train --budget gpu` on the staged library. Results land in $OUT (the
# device tool brings back at most 8 files). Each step is time-boxed so the rest still runs.
set -uo pipefail
out=${OUT:-/tmp/gpu-out}; mkdir -p "$out"
minutes=${TRAIN_MINUTES:-5}
exec > >(tee "$out/log.txt") 2>&1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
warp_wheel="/tmp/$(cat .gpu/rest/warp_wheel_name)"
cat .gpu/warp/part-* > "$warp_wheel" || exit 1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site \
  .gpu/rest/wheels/*.whl "$warp_wheel" || exit 1
mkdir -p /tmp/ams-cache && tar -C /tmp/ams-cache -xzf .gpu/rest/assets.tar.gz
export PYTHONPATH=/tmp/site:$PWD/src AMS_CACHE=/tmp/ams-cache PYTHONUNBUFFERED=1
python3 -c "import torch, mujoco, warp, mujoco_warp; print('torch', torch.__version__,
  'mujoco', mujoco.__version__, 'warp', warp.__version__, torch.cuda.get_device_name())"
for n in 1024 4096 8192; do
  timeout 240 python3 -m ams bench sim --backend warp --device cuda --num-envs "$n" \
    --seconds 20 --json | tail -n 1 | tee -a "$out/bench_sim.jsonl"
done
timeout $((minutes * 60 + 240)) python3 -m ams train --budget gpu --backend warp \
  --device cuda --motions .gpu/rest/lib --out /tmp/gpu-run --time-limit "$minutes"
cp /tmp/gpu-run/config.json /tmp/gpu-run/metrics.jsonl "$out/" 2>/dev/null
python3 - "$out/metrics.jsonl" <<'PY' | tee "$out/train_summary.json"
import json, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
perf = [r for r in rows if "Perf/steps_per_s" in r]
ev = [r for r in rows if "Eval/success_pct" in r]
print(json.dumps({"iterations": rows[-1]["iteration"],
                  "env_steps_per_s_last": perf[-1]["Perf/steps_per_s"] if perf else None,
                  "frame0_success_pct": [(r["iteration"], r["Eval/success_pct"]) for r in ev]}))
PY
