#!/usr/bin/env bash
# Issue 31's study at `cpu_pmask_x3` (results/README.md, "The study at `cpu_pmask_x3`"), run the way
# its sessions run it: workers over the job list below, in its order (seed 0 of every method first,
# then seed 1 of the DP and H3DP rows on peg-insert-side; from there the rows of the reading rule's
# primary pairs first (DP, DP (w/ depth), H3DP), then DP3's, one of item 5's methods, and the stage
# variant's, our named deviation, last; its shelf-place seed 1 was under way when DP3 moved ahead of
# it; the shelf-place runs, the shorter, go ahead of peg-insert-side's where that lets a session's
# ~180 min finish one more run). `harness run`
# itself skips a job that is complete or held by another worker and resumes one from its checkpoint,
# so a worker can be killed and started again at any time. After a job completes, a worker also
#   - re-evaluates an H3DP run's final weights with f̂_K at every stage (20 episodes), the study's
#     diagnostic of coarse-to-fine inference (eval_20_hierarchical_action-false.json), and measures
#     their offline fit so too (offline_fit_hierarchical_action-false.json),
#   - gives an H3DP (Eq. 5) run's per-stage denoising error with its own f̂_k against f̂_K
#     (scripts/stage_condition_error.py, to stage_condition_error.txt in the run's folder),
#   - splits an image run's vision reliance by input (`harness analyze reliance`), and
#   - measures every run's executed-action error on its training and held-out demos (`harness analyze fit`),
# each once. Training runs at the study's one code version (STUDY_COMMIT, from its own worktree); the
# diagnostics at DIAG_CODE's, which each file records.
#
# usage: scripts/study_x3.sh WORKER      (a second worker, started a few seconds later, shares the list)
# On this 2-core machine run one worker at 2 torch threads (the default): an H3DP (Eq. 5) epoch on
# shelf-place takes ~17 s so (seed 1, the sixteenth session), against ~52 s beside a second worker's
# 1-thread job (seed 0's train.jsonl), so one worker finishes a run in ~50 min, within a session (a
# machine that comes up fresh each session keeps only the runs that finish in it), and gets through
# more runs an hour than two. A run's record gives its torch threads (device_name).
# On a machine without runs/pmask_x3 (a fresh one), copy the committed records there first
# (`mkdir -p runs/pmask_x3 && cp -a results/study_x3/metaworld runs/pmask_x3/`): they count as done, and,
# without weights, the diagnostics below pass them by.
# env:   STUDY_CODE  a worktree at STUDY_COMMIT (default: ../study beside this checkout;
#                    make it with `git worktree add --detach ../study 4a1a45d`)
#        DIAG_CODE   the checkout the diagnostics run from (default: this one), refused with uncommitted
#                    changes (each file records its code SHA); name a clean worktree while this one is edited
#        RUNS        the results store (default: runs/pmask_x3)    DATA  demo stores (default: data)
#        LOGS        one log a job (default: runs/logs)
#        THREADS     torch threads a job (default: the machine's cores, for one worker)
# bash reads a script as it runs it: change this file (or check out another version) only while no
# worker runs.
# Afterwards: scripts/study_x3_tables.sh (`harness export` into results/study_x3, then the report's
# tables and figures from the committed records).
set -u
STUDY_COMMIT=4a1a45d
# The budget file the study's records were trained under (it postdates STUDY_COMMIT, so it is read from
# this checkout): another would train under another config hash, which `harness run` refuses to resume.
BUDGET_SHA256=621ec47c801336d48e5a02971f662ab54aea90b70cc10141050e100b2cc2b8dd
root=$(cd "$(dirname "$0")/.." && pwd)
worker=${1:?usage: scripts/study_x3.sh WORKER}
study=${STUDY_CODE:-$root/../study}
diag=$(realpath -m "${DIAG_CODE:-$root}")
runs=$(realpath -m "${RUNS:-$root/runs/pmask_x3}")
data=$(realpath -m "${DATA:-$root/data}")
logs=$(realpath -m "${LOGS:-$root/runs/logs}")
python=$root/.venv/bin/python
budget=$root/harness/configs/budgets/cpu_pmask_x3.yaml
if [[ $(git -C "$study" rev-parse HEAD 2>/dev/null) != "$STUDY_COMMIT"* ]]; then
  echo "error: $study is not a worktree at the study's commit $STUDY_COMMIT (git worktree add --detach $study $STUDY_COMMIT)" >&2
  exit 2
fi
if [[ $(sha256sum "$budget" 2>/dev/null | cut -d' ' -f1) != "$BUDGET_SHA256" ]]; then
  echo "error: $budget is not the budget the study trained under (sha256 $BUDGET_SHA256)" >&2
  exit 2
fi
[ -x "$python" ] || { echo "error: no $python (bash scripts/setup.sh)" >&2; exit 2; }
[ -f "$diag/harness/report/offline_fit.py" ] || { echo "error: DIAG_CODE $diag is not a checkout of this project with \`harness analyze fit\`" >&2; exit 2; }
if [ -n "$(git -C "$diag" status --porcelain --untracked-files=no 2>&1)" ]; then
  echo "error: DIAG_CODE $diag has uncommitted changes, which its analyses would record as a -dirty code SHA; commit them or name a clean worktree (git worktree add --detach ../diag HEAD)" >&2
  exit 2
fi
mkdir -p "$logs"
export OMP_WAIT_POLICY=PASSIVE MUJOCO_GL=egl OMP_NUM_THREADS=${THREADS:-$(nproc)}

# A job runs in the background and the worker waits on it, so a signal to the worker reaches it at
# once (bash defers a trap until a foreground child ends): the job is stopped, the step's lock
# removed, and the worker ends. Killed with the job still in training, `harness run` resumes it from
# its checkpoint the next time a worker reaches it.
child="" lock=""
stop() {
  [ -n "$child" ] && kill -TERM -- "-$child" 2>/dev/null && wait "$child"
  [ -n "$lock" ] && rm -rf "$lock"
  echo "$(date -u +%FT%H:%M) $worker stopped" >> "$logs/queue.log"
  exit 143
}
trap stop INT TERM
step() {  # step LOG DIR COMMAND...: COMMAND run from DIR, its output to LOG, its exit status said in queue.log
  local log=$1 dir=$2
  shift 2
  (cd "$dir" && exec setsid "$@") < /dev/null >> "$log" 2>&1 &  # its own process group: stop() ends it all
  child=$!
  wait "$child"
  local rc=$?
  child=""
  [ "$rc" -eq 0 ] || echo "$(date -u +%FT%H:%M) $worker: exit $rc: $* (see $log)" >> "$logs/queue.log"
}
# once per finished run: the directory is the lock (mkdir is atomic), holding its worker's pid, so the
# other worker skips a step under way and takes over one a killed worker left
once() {  # once RUN FILE-IT-WRITES STEP-ARGS...
  local run=$1 done_file=$2 holder
  shift 2
  [ -e "$done_file" ] && return
  if ! mkdir "$run/.step_lock" 2>/dev/null; then
    holder=$(cat "$run/.step_lock/pid" 2>/dev/null)
    { [ -z "$holder" ] || kill -0 "$holder" 2>/dev/null; } && return
    rm -rf "$run/.step_lock"
    mkdir "$run/.step_lock" 2>/dev/null || return
  fi
  lock=$run/.step_lock
  echo $$ > "$lock/pid"
  [ -e "$done_file" ] || step "$@"
  rm -rf "$lock"
  lock=""
}

complete() { grep -q '"status": "complete"' "$1/run.json" 2>/dev/null; }  # complete RUN: its record says so

while read -r task policy seed; do
  log=$logs/${task}_${policy}_s${seed}.log
  run=$runs/metaworld/$task/$policy/cpu_pmask_x3/seed_$seed
  # a finished run is passed to its diagnostics without `harness run`, whose start-up (imports, the
  # demo store's hash) takes ~20 s a job; the budget's hash, checked above, is the one it trained under
  if ! complete "$run"; then
    echo "$(date -u +%FT%H:%M) $worker -> $task $policy seed $seed" >> "$logs/queue.log"
    step "$log" "$study" "$python" -m harness.cli run --suite metaworld --tasks "$task" --policies "$policy" \
      --seeds 1 --first-seed "$seed" --budget "$budget" --out "$runs" --data "$data" --quiet
  fi
  # the steps after training need its weights (a record copied from an earlier machine has none)
  complete "$run" && [ -e "$run/checkpoints/policy.pt" ] || continue
  if [[ $policy == h3dp* ]]; then
    once "$run" "$run/eval_20_hierarchical_action-false.json" "$log" "$diag" "$python" -m harness.cli eval \
      --run "$run" --episodes 20 --workers 1 --option "$policy.hierarchical_action=false"
    once "$run" "$run/offline_fit_hierarchical_action-false.json" "$log" "$diag" "$python" -m harness.cli analyze \
      fit --run "$run" --option "$policy.hierarchical_action=false"
  fi
  if [[ $policy == h3dp ]]; then  # Eq. 5's runs (the stage variant's ratio is 1 by construction)
    once "$run" "$run/stage_condition_error.txt" "$log" "$diag" bash -c 'out=$1/stage_condition_error.txt
      { echo "# python scripts/stage_condition_error.py $1, at $(git rev-parse --short HEAD)"
        "$0" scripts/stage_condition_error.py "$1"; } > "$out.tmp" && mv "$out.tmp" "$out"' "$python" "$run"
  fi
  if [[ $policy != dp-blind ]]; then
    once "$run" "$run/reliance_by_input.json" "$log" "$diag" "$python" -m harness.cli analyze reliance --run "$run"
  fi
  once "$run" "$run/offline_fit.json" "$log" "$diag" "$python" -m harness.cli analyze fit --run "$run"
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
peg-insert-side dp 2
shelf-place dp 2
peg-insert-side dp_depth 2
shelf-place h3dp 1
shelf-place h3dp 2
shelf-place dp_depth 2
peg-insert-side h3dp 2
shelf-place h3dp-stage-condition 1
shelf-place dp3 0
shelf-place dp3 1
shelf-place h3dp-stage-condition 2
peg-insert-side dp3 1
shelf-place dp3 2
peg-insert-side dp3 2
peg-insert-side h3dp-stage-condition 2
JOBS
echo "$(date -u +%FT%H:%M) $worker done" >> "$logs/queue.log"
