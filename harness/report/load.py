"""Finished runs as the report reads them: one row per run with its provenance (which policy code
trained it, against this checkout's) and its cost, and the expert-success measurements beside them."""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from harness import provenance, registry
from harness.budgets import base_policy, resolve
from harness.errors import HarnessError
from harness.provenance import REPO_ROOT
from harness.runs import RunDir, run_records, work_cost


def provenance_note(policy_provenance: dict) -> str:
    """What a reader must see beside the method name (e.g. an encoder left at random initialisation)."""
    return "random init" if policy_provenance.get("encoder_weights") == "random" else ""

# "uncommitted" names the policy files' hash too: two dirty trees at one commit are two codes.
CODE_NOTES = {"older": "older code {sha}", "uncommitted": "uncommitted code {sha}, policy files {files}",
              "unknown": "code {sha} unknown here"}


def _code_note(status: str, sha: str, files_hash: str | None) -> str:
    """CODE_NOTES' text of a code origin ("" for this checkout's code)."""
    files = files_hash[:8] if files_hash else "unrecorded"
    return CODE_NOTES[status].format(sha=sha, files=files) if status else ""


@dataclass(frozen=True)
class CodeOrigin:
    """Which policy code a run trained with, against this checkout's."""

    status: str  # "" (this checkout's policy code), or a key of CODE_NOTES
    files_hash: str | None  # its policy files' source hash (recorded, else read from git); None: not known;
    # "" for a policy from an outside package (not this repository's to compare)
    code_sha: str  # the commit it ran at, as recorded

    @property
    def sha(self) -> str:
        """The commit, 7 digits, as the notes print it."""
        return self.code_sha[:7]

    @property
    def version(self) -> str:
        """What names that code: its policy files' hash where known, else its commit."""
        return self.files_hash if self.files_hash is not None else f"commit {self.code_sha}"

    @property
    def note(self) -> str:
        """CODE_NOTES' text ("" for this checkout's code)."""
        return _code_note(self.status, self.sha, self.files_hash)


def code_origin(record) -> CodeOrigin:
    """Whether a run trained on this checkout's policy code: the same source files (its policy's
    modules and what they import from this repository) or not. A record holds the hash of those
    files; an older record without it is compared through git (its commit against HEAD). The
    harness's own files are not compared."""
    from harness.policy_factory import policy_source_files

    files = policy_source_files(record.identity.policy)
    if not files and registry.module_of("policies", base_policy(record.identity.policy)):
        return CodeOrigin("", "", record.code_sha)  # a policy from an outside package: not this repository's to compare
    files_hash = record.policy_source_hash
    if files_hash is not None and files:
        if files_hash == provenance.source_hash(files):
            return CodeOrigin("", files_hash, record.code_sha)
        status = "uncommitted" if record.code_sha.endswith("-dirty") else "older"
    else:
        status = provenance.code_status(record.code_sha, files)
        if status == "current":  # today's hash, as a record holding it would: one seed, one version
            return CodeOrigin("", provenance.source_hash(files), record.code_sha)
        files_hash = provenance.source_hash_at(record.code_sha, files) if status == "older" else None
    return CodeOrigin(status, files_hash or None, record.code_sha)


def code_note(record) -> str:
    """Beside a run trained by other code than this checkout's: `older code <sha>` when its policy's
    source files differ from today's, `uncommitted code <sha>` when they differ and it ran on a dirty
    tree (`, policy files <hash>`: two dirty trees at one commit are two codes), `code <sha> unknown
    here` when that cannot be told."""
    return code_origin(record).note


def current_code_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of today's policy code, which pick the tasks methods share; all rows when none is."""
    return frame[frame.current_code] if frame.current_code.any() else frame


def join_notes(*notes: str) -> str:
    """A row's note from its parts (provenance, options, code), the empty ones left out."""
    return ", ".join(n for n in notes if n)


def run_note(record) -> str:
    """The note of one run on its own (the console's table): its provenance, options and code notes."""
    return join_notes(policy_note(record), code_note(record))


def policy_note(record) -> str:
    """What a run's policy was: its provenance note, then the options its budget does not set, less
    those the provenance note already names (dp_dinov2's `weights: random` is its "random init")."""
    said = provenance_note(record.policy_provenance)
    return join_notes(said, options_note(record, skip=SAID_BY_PROVENANCE if said else ()))


SAID_BY_PROVENANCE = ("weights",)


def options_note(record, skip: tuple[str, ...] = ()) -> str:
    """The policy options a run trained with that its budget does not set (today's budget file): a
    lever given with `--option` (`proprio_mask=true`), or a budget changed since. A run under a lever
    is another method, and gets a row of its own. "" when the budget cannot be read here."""
    identity = record.identity
    theirs = _budget_policy_options(identity.budget, identity.suite, identity.policy, record.group)
    if theirs is None:
        return ""
    ours = json.loads(json.dumps(record.config.policy_options))
    changed = {key: value for key, value in ours.items() if theirs.get(key, object()) != value and key not in skip}
    dropped = sorted(set(theirs) - set(ours) - set(skip))
    return ", ".join([f"{key}={value if isinstance(value, str) else json.dumps(value)}"
                      for key, value in sorted(changed.items())] + [f"{key} unset" for key in dropped])


@functools.cache
def _budget_policy_options(budget: str, suite: str, policy: str, group: str) -> dict | None:
    """Today's policy options of a budget as JSON values (lists, not tuples), read once per report for
    every run that shares them; None when the budget cannot be read here."""
    try:
        return json.loads(json.dumps(resolve(budget, suite, policy, group).policy_options))
    except HarnessError:
        return None


def _task_episode_cap(record) -> int:
    """The protocol's episode cap of a run's task, from its suite config (ManiSkill's tasks name
    their own); the suite-level cap when the suite cannot be built here."""
    try:
        return registry.get("suites", record.identity.suite)(record.suite_config).episode_cap(record.identity.task)
    except HarnessError:
        return record.suite_config.max_episode_steps


def impossible_numbers(record) -> str | None:
    """Why a finished record's numbers cannot be true (a success rate that is not a finite number in
    [0, 1], a top-k below 1, a time that is negative or not finite), or None."""
    rates = {"success_top_k": record.success_top_k, "success_final": record.success_final,
             "success_untrained": record.success_untrained,
             **{f"evaluations[{i}].success_rate": e.success_rate for i, e in enumerate(record.evaluations)}}
    for key, value in rates.items():
        if value is not None and not (math.isfinite(value) and 0 <= value <= 1):
            return f"{key} is {value!r}, not a success rate in [0, 1]"
    if record.top_k is not None and record.top_k < 1:
        return f"top_k is {record.top_k!r}, not at least 1"
    timings = record.timings
    seconds = ("seconds_this_session", "cpu_seconds_this_session", "work_seconds", "work_cpu_seconds")
    for key, value in ({} if timings is None else {key: getattr(timings, key) for key in seconds}).items():
        if value is not None and not (math.isfinite(value) and value >= 0):
            return f"timings.{key} is {value!r}, not a duration"
    return None


def load_runs(runs_root: Path) -> pd.DataFrame:
    """One row per finished run (each record left out, as unfinished or failed, is named). Runs of one
    policy code (the same source hash) share one note, and so one table row, whichever commits they
    ran at: the note names the first commit they ran at (by start time) and counts the others, over
    the runs of that policy and budget in every suite."""
    rows = []
    for record, path in run_records(runs_root):
        if not record.finished_ok:
            print(f"note: {path} is left out: status {record.status!r}"
                  + ("" if record.status != "complete" else ", no top-k success"))
            continue
        impossible = impossible_numbers(record)
        if impossible:  # a hand-edited or corrupted record: skipped like an unreadable one, never averaged
            print(f"warning: skipping {path / 'run.json'}: {impossible}")
            continue
        identity, origin = record.identity, code_origin(record)
        rows.append({"suite": identity.suite, "group": record.group, "task": identity.task,
                     "policy": identity.policy, "budget": identity.budget, "seed": identity.seed,
                     "success": 100 * record.success_top_k, "top_k": record.top_k,
                     "untrained": np.nan if record.success_untrained is None else 100 * record.success_untrained,
                     "protocol_k": record.suite_config.top_k, "benchmark": record.suite_config.benchmark,
                     "evaluations": record.evaluations,
                     "provenance_note": policy_note(record),
                     "code_status": origin.status, "code_version": origin.version,
                     "code_files_hash": origin.files_hash, "code_sha": origin.sha,
                     "current_code": not origin.status, "started": record.started,
                     "episodes": record.config.eval.episodes,
                     "episode_cap": record.config.eval.max_episode_steps or _task_episode_cap(record),
                     "vision": record.vision, "layouts": record.layouts,
                     "inputs": _input_reliance(record, path), "fit": _action_fit(record, path),
                     **run_cost(record), "path": str(path)})
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    frame = _latest_of_repeated_seeds(frame)

    def first_commit_and_count(group: pd.DataFrame) -> str:
        shas = list(dict.fromkeys(group.sort_values("started", kind="stable").code_sha))
        return shas[0] + (f" +{len(shas) - 1}" if len(shas) > 1 else "")

    keys = ["policy", "budget", "code_status", "code_version"]
    named = frame.groupby(keys, sort=False)[["started", "code_sha"]].apply(first_commit_and_count).rename("commits")
    commits = frame.join(named, on=keys).commits
    frame["note"] = [join_notes(provenance, _code_note(status, sha, files_hash)) for provenance, status, sha, files_hash
                     in zip(frame.provenance_note, frame.code_status, commits, frame.code_files_hash, strict=True)]
    return frame


def _input_reliance(record, path: Path):
    """The run's reliance by input where it belongs to these weights (InputReliance.of_record)."""
    run_dir = RunDir(path)
    return _analysis_of_record(record, run_dir.input_reliance, run_dir.reliance_by_input, "reliance by input",
                               "held-out demos or last probe", "harness analyze reliance")


def _action_fit(record, path: Path):
    """The run's offline fit where it is of these weights (ActionFit.of_record)."""
    run_dir = RunDir(path)
    return _analysis_of_record(record, run_dir.action_fit, run_dir.offline_fit, "offline fit",
                               "demos or the training's finish", "harness analyze fit")


def _analysis_of_record(record, read, file: Path, label: str, what_differs: str, command: str):
    """An analysis file beside a record (`read()`), where it belongs to the record's weights; a damaged or
    stale file is said and left out, like an unreadable record."""
    try:
        analysis = read()
    except HarnessError as exc:
        print(f"warning: {label} left out: {exc}")
        return None
    if analysis is not None and not analysis.of_record(record):
        print(f"warning: {label} left out: {file} is not of this record's weights (its {what_differs} differ; run "
              f"`{command}` again)")
        return None
    return analysis


def run_cost(record) -> dict[str, float]:
    """A finished run's wall and CPU seconds over all its sessions (harness.runs.work_cost), NaN where
    not known."""
    return {key: np.nan if value is None else value
            for key, value in zip(("wall_seconds", "cpu_seconds"), work_cost(record), strict=True)}


def _latest_of_repeated_seeds(frame: pd.DataFrame) -> pd.DataFrame:
    """One run per seed of a row: a seed run twice by the same policy code (two copies of a record, a
    rerun in another folder) would otherwise count twice in its mean. The later run is kept, and each
    one left out is named."""
    identity = ["suite", "task", "policy", "budget", "seed", "code_status", "code_version"]
    ordered = frame.sort_values("started", kind="stable")
    repeated = ordered.duplicated(identity, keep="last")
    kept = ordered[~repeated].set_index(identity).path
    for _, row in ordered[repeated].iterrows():
        print(f"warning: {row.path} repeats seed {row.seed} of {row.policy} on {row.suite}/{row.task} "
              f"({row.budget}); the report uses the later run, {kept[tuple(row[identity])]}")
    return frame[~frame.index.isin(ordered[repeated].index)]


def expert_csvs(runs_root: Path) -> dict[str, pd.DataFrame]:
    found = {}
    for folder in (REPO_ROOT / "results", runs_root):  # the runs root's own measurement wins
        for path in sorted(Path(folder).glob("expert_success_*.csv")):
            found[path.stem.removeprefix("expert_success_")] = pd.read_csv(path)
    return found
