"""The paper's evaluation protocol, pinned: Table 1's aggregation, top-k with enough evaluations,
the episode cap of the benchmark the paper follows."""

import pandas as pd
import pytest

from harness import registry
from harness.budgets import BUDGET_NAMES, load_budget, resolve, variants
from harness.evaluate.metrics import paper_average, top_k_phrase
from harness.report import paper
from harness.suites.base import SuiteConfig

POLICIES = ("dp", "dp_depth", "h3dp", "dp3", "carp", "dp_dinov2")


def test_table_1_average_is_the_mean_of_group_means_with_sample_std():
    """Our aggregation applied to the paper's own per-task numbers reproduces Table 1 to ±0.1."""
    per_task = paper.load("results_per_task")
    per_task["column"] = per_task.benchmark + " " + per_task.group.fillna("")
    table1 = paper.load("summary_table").set_index("method")
    for method, rows in per_task.groupby("method"):
        mean, std = paper_average(rows.groupby("column").success_rate.mean().values)
        assert mean == pytest.approx(table1.loc[method, "Average (44)"], abs=0.1), method
        assert std == pytest.approx(table1.loc[method, "Average std"], abs=0.1), method
    # The old aggregation (mean over the 44 tasks, ddof 0) does not: H3DP would read 78.9 ± 21.0.
    h3dp = per_task[per_task.method == "H3DP"].success_rate
    assert abs(h3dp.mean() - table1.loc["H3DP", "Average (44)"]) > 1.0
    assert paper_average([80.0])[1] != paper_average([80.0])[1]  # one group: no spread (NaN)


@pytest.mark.parametrize("budget", BUDGET_NAMES)
@pytest.mark.parametrize("policy", POLICIES)
def test_every_budget_evaluates_at_least_2k_times_or_once_at_the_end(budget, policy):
    for suite in ["metaworld", *((load_budget(budget).get("suites") or {}).keys())]:
        config = resolve(budget, suite, policy)
        # A budget may name a benchmark no suite covers yet (RoboTwin: the single highest, k = 1).
        protocol_k = SuiteConfig.packaged(suite).top_k if suite in registry.names("suites") else 1
        k = config.eval.top_k or protocol_k
        assert k <= protocol_k, (budget, suite, policy)  # a budget may only lower the protocol's k
        evaluations = len(config.train.evaluation_epochs())
        # Top-k selects among at least 2k evaluations, or a budget reports its one final evaluation
        # (the first command's `quick`), with nothing to select.
        assert evaluations >= 2 * k or (budget == "quick" and evaluations == k == 1), (budget, suite, policy)


def test_the_paper_budget_evaluates_15_times_as_section_4_1_1():
    assert resolve("paper", "metaworld", "h3dp").train.evaluation_epochs() == list(range(200, 3001, 200))


def test_a_run_with_k_or_fewer_evaluations_never_says_top_k():
    assert top_k_phrase(5, 5) == "mean of 5 evaluations" and top_k_phrase(5, 1) == "1 evaluation"
    assert top_k_phrase(5, 15) == "top-5" and top_k_phrase(1, 3) == "best"


def test_report_caption_says_what_was_computed():
    from harness.report.aggregate import top_k_caption
    from harness.runs import CurvePoint

    runs = pd.DataFrame({"top_k": [5, 5], "protocol_k": [5, 5],
                         "evaluations": [[CurvePoint(e, 0.5) for e in range(6)],
                                         [CurvePoint(e, 0.5) for e in range(16)]]})
    assert top_k_caption(runs) == "the mean of all 5 (k=5 needs more) / the mean of the 5 highest"
    quick = pd.DataFrame({"top_k": [1], "protocol_k": [5], "evaluations": [[CurvePoint(e, 0.5) for e in (0, 15, 20)]]})
    assert top_k_caption(quick) == "the highest (k=1: the budget's, below the protocol's 5)"


def test_meta_world_episodes_are_capped_at_the_protocols_200_steps():
    """3D Diffusion Policy's Meta-World runner caps episodes at 200 steps; Meta-World's own 500 would
    inflate every method."""
    assert SuiteConfig.packaged("metaworld").max_episode_steps == 200
    for budget in ("cpu", "paper"):
        assert resolve(budget, "metaworld", "h3dp").eval.max_episode_steps is None  # the suite's cap
    assert all(v["policy"] for v in variants().values())


@pytest.mark.parametrize("budget", BUDGET_NAMES)
def test_no_budget_clips_gradients_as_the_official_training_loops(budget):
    """Neither Diffusion Policy's nor 3D Diffusion Policy's training loop clips gradients."""
    for policy in POLICIES:
        assert resolve(budget, "metaworld", policy).train.grad_clip is None, (budget, policy)
