#!/usr/bin/env bash
# Issue 31's study at `cpu_pmask_x3` (results/README.md, "The study at `cpu_pmask_x3`"), run the way
# its sessions run it: one worker per core over the job list below, in its order (seed 0 of every
# method first, then seeds 1-2 of the DP and H3DP rows, DP3's last). `harness run` itself skips a job
# that is complete or held by the other worker and resumes one from its checkpoint, so a worker can
# be killed and started again at any time. After a job completes, a worker also
#   - re-evaluates an H3DP run's final weights with f̂_K at every stage (20 episodes), the study's
#     diagnostic of coarse-to-fine inference (eval_20_hierarchical_action-false.json), and
#   - splits an image run's vision reliance by input (`harness analyze reliance`),
# each once. Training runs at the study's one code version (STUDY_COMMIT, from its own worktree); the
# diagnostics at this checkout's, which each file records.
#
# usage: scripts/study_x3.sh WORKER      start one per core, a few seconds apart (e.g. A, then B)
# env:   STUDY_CODE  a worktree at STUDY_COMMIT (default: ../study beside this checkout;
#                    make it with `git worktree add --detach ../study 4a1a45d`)
#        RUNS        the results store (default: runs/pmask_x3)    DATA  demo stores (default: data)
#        LOGS        one log a job (default: runs/logs)
# Afterwards: `harness export --runs runs/pmask_x3 --into results/study_x3` and
# `harness report --runs results/study_x3 --out DIR --table per_task --ci`.
set -u
STUDY_COMMIT=4a1a45d
root=$(cd "$(dirname "$0")/.." && pwd)
worker=${1:?usage: scripts/study_x3.sh WORKER}
study=${STUDY_CODE:-$root/../study}
runs=$(realpath -m "${RUNS:-$root/runs/pmask_x3}")
data=$(realpath -m "${DATA:-$root/data}")
logs=$(realpath -m "${LOGS:-$root/runs/logs}")
python=$root/.venv/bin/python
budget=$root/harness/configs/budgets/cpu_pmask_x3.yaml
if [[ $(git -C "$study" rev-parse HEAD 2>/dev/null) != "$STUDY_COMMIT"* ]]; then
  echo "error: $study is not a worktree at the study's commit $STUDY_COMMIT (git worktree add --detach $study $STUDY_COMMIT)" >&2
  exit 2
fi
[ -x "$python" ] || { echo "error: no $python (bash scripts/setup.sh)" >&2; exit 2; }
mkdir -p "$logs"
export OMP_WAIT_POLICY=PASSIVE MUJOCO_GL=egl OMP_NUM_THREADS=1

while read -r task policy seed; do
  log=$logs/${task}_${policy}_s${seed}.log
  echo "$(date -u +%FT%H:%M) $worker -> $task $policy seed $seed" >> "$logs/queue.log"
  (cd "$study" && "$python" -m harness.cli run --suite metaworld --tasks "$task" --policies "$policy" --seeds 1 \
     --first-seed "$seed" --budget "$budget" --out "$runs" --data "$data" --quiet >> "$log" 2>&1)
  run=$runs/metaworld/$task/$policy/cpu_pmask_x3/seed_$seed
  grep -q '"status": "complete"' "$run/run.json" 2>/dev/null || continue
  # mkdir is the lock: the other worker, finding the same finished run, skips the step
  if [[ $policy == h3dp* ]] && [ ! -e "$run/eval_20_hierarchical_action-false.json" ] && mkdir "$run/.diag_lock" 2>/dev/null; then
    (cd "$root" && "$python" -m harness.cli eval --run "$run" --episodes 20 --workers 1 \
       --option "$policy.hierarchical_action=false" >> "$log" 2>&1)
    rmdir "$run/.diag_lock"
  fi
  if [[ $policy != dp-blind ]] && [ ! -e "$run/reliance_by_input.json" ] && mkdir "$run/.input_lock" 2>/dev/null; then
    (cd "$root" && "$python" -m harness.cli analyze reliance --run "$run" >> "$log" 2>&1)
    rmdir "$run/.input_lock"
  fi
done <<'JOBS'
peg-insert-side dp-blind 0
peg-insert-side dp-blind 1
peg-insert-side dp-blind 2
shelf-place dp-blind 0
shelf-place dp-blind 1
shelf-place dp-blind 2
peg-insert-side dp 0
peg-insert-side dp_depth 0
peg-insert-side h3dp 0
peg-insert-side h3dp-stage-condition 0
shelf-place dp 0
shelf-place dp_depth 0
shelf-place h3dp 0
shelf-place h3dp-stage-condition 0
peg-insert-side dp3 0
peg-insert-side dp 1
peg-insert-side dp_depth 1
peg-insert-side h3dp 1
peg-insert-side h3dp-stage-condition 1
shelf-place dp 1
shelf-place dp_depth 1
shelf-place h3dp 1
shelf-place h3dp-stage-condition 1
peg-insert-side dp 2
peg-insert-side dp_depth 2
peg-insert-side h3dp 2
peg-insert-side h3dp-stage-condition 2
shelf-place dp 2
shelf-place dp_depth 2
shelf-place h3dp 2
shelf-place h3dp-stage-condition 2
shelf-place dp3 0
peg-insert-side dp3 1
shelf-place dp3 1
peg-insert-side dp3 2
shelf-place dp3 2
JOBS
echo "$(date -u +%FT%H:%M) $worker done" >> "$logs/queue.log"
