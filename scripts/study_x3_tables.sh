#!/usr/bin/env bash
# Refreshes results/study_x3 from a study's results store (scripts/study_x3.sh's): the finished runs'
# small records (`harness export`, which refuses to overwrite a committed file that differs), then
# the report's per-run, per-task, vision, cost, fit and interval tables and its figures, regenerated
# from the committed records alone (so a fresh clone gets the same bytes).
# usage: scripts/study_x3_tables.sh [RUNS]     RUNS: the results store (default: runs/pmask_x3)
# env:   REPORT_CODE  the checkout the report runs from (default: this one)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
runs=$(realpath -m "${1:-$root/runs/pmask_x3}")
code=$(realpath -m "${REPORT_CODE:-$root}")
python=$root/.venv/bin/python
into=$root/results/study_x3
[ -x "$python" ] || { echo "error: no $python (bash scripts/setup.sh)" >&2; exit 2; }
[ -d "$runs/metaworld" ] || { echo "error: $runs holds no metaworld runs" >&2; exit 2; }
"$python" -m harness.cli export --runs "$runs" --into "$into"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
(cd "$code" && "$python" -m harness.cli report --runs "$into" --out "$out" --table per_task --ci)
# the report's Markdown tables and figures are what results/study_x3 keeps (its LaTeX and CSV are
# derived from the same numbers)
for f in "$out"/*_metaworld.md "$out"/*_metaworld.png; do  # each replaced whole (a copy, then a rename)
  cp "$f" "$into/.$(basename "$f").tmp" && mv "$into/.$(basename "$f").tmp" "$into/$(basename "$f")"
done
echo "results/study_x3: $(ls "$into"/*_metaworld.md "$into"/*_metaworld.png | wc -l) tables and figures refreshed"
