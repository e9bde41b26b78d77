#!/usr/bin/env bash
# Grid throughput on this machine: N smoke jobs (DP, seeds 0..N-1) with the local backend, then on a
# local Ray with 2 workers (the smoke budget asks 1 CPU per training job), demos collected first, one
# after the other in one script so the ratio compares. Usage: bash bench/grid_throughput.sh [N] [DIR]
set -euo pipefail
jobs="${1:-4}"; dir="${2:-$(mktemp -d)}"
harness="$(cd "$(dirname "$0")/.." && pwd)/.venv/bin/harness"
export OMP_WAIT_POLICY=PASSIVE MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS=1
cd "$dir"
"$harness" run --suite smoke --budget smoke --seeds 1 --out warmup --data data --quiet > /dev/null  # collects the demos
t0=$(date +%s.%N)
"$harness" run --suite smoke --budget smoke --seeds "$jobs" --out local --data data --quiet > local.log 2>&1
t1=$(date +%s.%N)
"$harness" run --suite smoke --budget smoke --seeds "$jobs" --out ray --data data --quiet --backend ray --ray-cpus 2 \
  > ray.log 2>&1
t2=$(date +%s.%N)
python3 -c "l = $t1 - $t0; r = $t2 - $t1; print(f'{$jobs} smoke jobs: local {l:.1f} s, ray with 2 workers {r:.1f} s, ' \
  f'throughput ray/local {l / r:.2f}x')"
tail -n 1 local.log ray.log
