"""How often the vision study's reading rule (harness.report.vision_comparison) gives a verdict, on
simulated studies of its design: 2 tasks x 3 seeds a method, each run's score the top-5 mean of 10
evaluations of 20 episodes (cpu_pmask_x3's protocol).

A run's success rate q is drawn per seed from a Beta with mean p and concentration KAPPA (seeds differ:
the blind control's three hammer seeds got 5, 22 and 15%), and each evaluation's successes from
Binomial(20, q). Where X and Y share p, any verdict is a false one; where they differ, the share of
"X beats Y" is the rule's power for that gap. The production code path decides each verdict.

    python scripts/reading_rule_power.py --studies 60 --out results/study_x3/reading_rule_power.md
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from harness.atomic import write_text_atomic
from harness.report import vision_comparison
from harness.report.markdown import to_markdown
from harness.runs import VisionReliance

TASKS, SEEDS, EVALUATIONS, EPISODES, TOP_K = 2, 3, 10, 20, 5
KAPPA = 20.0
SEES = [VisionReliance(epoch=150, step=7650, reliance=5.0, reliance_std=0.0, loss_true=0.1, loss_shuffled=0.6,
                       windows=256)]
# (X's p, Y's p) per task: nulls at this budget's levels, then gaps
SCENARIOS = [(0.05, 0.05), (0.20, 0.20), (0.15, 0.05), (0.40, 0.05)]


def top_k_score(rng: np.random.Generator, p: float) -> float:
    """One run's top-k success (%) at true mean rate p."""
    q = rng.beta(p * KAPPA, (1 - p) * KAPPA) if 0 < p < 1 else p
    rates = rng.binomial(EPISODES, q, EVALUATIONS) / EPISODES
    return 100 * float(np.sort(rates)[-TOP_K:].mean())


def one_study(rng: np.random.Generator, p_x: float, p_y: float) -> str:
    rows = [{"suite": "metaworld", "task": f"t{t}", "policy": policy, "budget": "sim", "note": "", "seed": seed,
             "success": top_k_score(rng, p), "vision": SEES}
            for policy, p in (("h3dp", p_x), ("dp", p_y)) for t in range(TASKS) for seed in range(SEEDS)]
    (pair,) = vision_comparison.compare_pairs(pd.DataFrame(rows))
    verdict = pair.verdict
    return "X" if verdict.startswith("H3DP") else "Y" if verdict.startswith("DP") else "none"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--studies", type=int, default=60, help="simulated studies per scenario")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="the Markdown table to write")
    args = parser.parse_args()
    if args.studies < 1:
        raise SystemExit("error: --studies must be at least 1")
    from tqdm import tqdm

    rng = np.random.default_rng(args.seed)
    rows = []
    for p_x, p_y in SCENARIOS:
        outcomes = pd.Series([one_study(rng, p_x, p_y) for _ in tqdm(range(args.studies), desc=f"{p_x} vs {p_y}")])
        shares = outcomes.value_counts(normalize=True)
        rows.append({"X's p": f"{100 * p_x:.0f}%", "Y's p": f"{100 * p_y:.0f}%",
                     "X beats Y (%)": 100 * shares.get("X", 0.0), "Y beats X (%)": 100 * shares.get("Y", 0.0),
                     "no difference detectable (%)": 100 * shares.get("none", 0.0), "studies": args.studies})
    text = (f"The reading rule on simulated studies ({TASKS} tasks x {SEEDS} seeds a method, top-{TOP_K} of "
            f"{EVALUATIONS} evaluations of {EPISODES} episodes; a seed's rate ~ Beta(mean p, concentration {KAPPA:g}); "
            f"numpy seed {args.seed}; `python scripts/reading_rule_power.py --studies {args.studies}`). "
            "Equal p: any verdict is false.\n\n" + to_markdown(pd.DataFrame(rows)))
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
