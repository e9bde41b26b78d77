"""`harness analyze spectrum --run RUN`: how the frequency content of the action chunk evolves
during denoising (the paper's Section 4.1.3, Figure "Action DFT results").

On observation windows from the run's own demos, the trained policy samples as in evaluation while
every intermediate chunk a_t is recorded. At each stage boundary tau_K = T > ... > tau_0 = 0 (H3DP's
{tau_k / T}; the paper's defaults for other diffusion policies) we take the DFT of a_t over the T_p
time steps, per action dimension, and average its magnitude over dimensions and windows. A second
panel gives, per frequency, the share of the initial distance to the final chunk still left:
|F(a_tau) - F(a_0)| / |F(a_T) - F(a_0)| (1 at the noise, 0 at the end); low frequencies settling
first means this share falls sooner for them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness.atomic import write_atomic, write_text_atomic
from harness.errors import HarnessError

DEFAULT_BOUNDARIES = (0.0, 0.4, 0.6, 0.8, 1.0)  # the paper's stage boundaries (Appendix A)


def state_at_boundaries(trajectory: list[tuple[int, object]], boundaries: tuple[float, ...],
                        train_timesteps: int) -> list[tuple[str, int, object]]:
    """(t, a_t) inputs of every step and (-1, final) -> [(label, t, a)] at tau_K .. tau_0.

    tau_K is the initial noise, tau_0 the final chunk, and tau_k in between the first step input
    whose t <= tau_k."""
    states, last = [], len(boundaries) - 1
    for k in range(last, -1, -1):
        tau = boundaries[k] * train_timesteps
        if k == last:
            t, a = trajectory[0]
        elif boundaries[k] == 0.0:
            t, a = trajectory[-1]
        else:
            t, a = next(((t, a) for t, a in trajectory if 0 <= t <= tau), trajectory[-1])
        states.append((f"tau_{k}", t, a))
    return states


def analyze_spectrum(run: Path, out: Path | None, samples: int) -> pd.DataFrame:
    import torch

    from harness.data.sampler import WindowSampler
    from harness.runs import load_finished
    from policies.common import diffusion

    finished = load_finished(run)
    policy, config = finished.policy, finished.config
    if samples < 1:
        raise HarnessError(f"--samples must be at least 1, got {samples}")
    sampler = WindowSampler(finished.dataset, config.horizons, policy.obs_keys)
    picks = np.linspace(0, len(sampler) - 1, min(samples, len(sampler))).round().astype(int)
    windows = [sampler[int(i)] for i in picks]
    obs = {key: torch.from_numpy(np.stack([w[key] for w in windows])) for key in policy.obs_keys}
    torch.manual_seed(0)
    with diffusion.record_trajectory() as trajectory:
        policy.predict_action(obs)
    if not trajectory:
        raise HarnessError(f"{run}: policy {config.policy!r} does not sample by diffusion; no spectrum to analyse")
    boundaries = tuple(getattr(policy.config, "stage_boundaries", DEFAULT_BOUNDARIES))
    states = state_at_boundaries(trajectory, boundaries, config.diffusion["train_timesteps"])
    final = np.fft.rfft(states[-1][2].numpy(), axis=1)
    initial = np.abs(np.fft.rfft(states[0][2].numpy(), axis=1) - final).mean(axis=(0, 2))
    rows = []
    for label, t, actions in states:
        spectrum = np.fft.rfft(actions.numpy(), axis=1)
        magnitude = np.abs(spectrum).mean(axis=(0, 2))
        remaining = np.abs(spectrum - final).mean(axis=(0, 2)) / initial
        for frequency, (m, r) in enumerate(zip(magnitude, remaining, strict=True)):
            rows.append({"boundary": label, "t": t, "frequency": frequency, "magnitude": m, "distance_left": r})
    table = pd.DataFrame(rows)
    out = out or finished.run_dir.analysis
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "spectrum.csv", table.to_csv(index=False, float_format="%.5g"))
    identity = finished.record.identity
    figure = _plot(table, f"{config.policy} on {identity.task} ({config.budget}, seed {identity.seed}, "
                          f"{len(windows)} windows)")
    write_atomic(out / "spectrum.png", lambda tmp: figure.savefig(tmp, dpi=120, format="png"))
    import matplotlib.pyplot as plt

    plt.close(figure)
    pivot = table.pivot(index="boundary", columns="frequency", values="distance_left")
    pivot = pivot.reindex([label for label, _, _ in states])
    print("share of the distance to the final chunk left, per frequency (rows: tau_K = noise ... tau_0 = final):")
    print(pivot.round(3).to_string())
    print(f"wrote {out / 'spectrum.png'}, {out / 'spectrum.csv'}")
    return table


def _plot(table: pd.DataFrame, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    labels = list(dict.fromkeys(table.boundary))
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(labels)))
    for label, color in zip(labels, colors, strict=True):
        rows = table[table.boundary == label]
        t = int(rows.t.iloc[0])
        name = f"{label.replace('tau_', 'τ')} (t={'final' if t < 0 else t})"
        left.plot(rows.frequency, rows.magnitude, marker="o", color=color, label=name)
        right.plot(rows.frequency, rows.distance_left, marker="o", color=color, label=name)
    left.set_yscale("log")
    left.set_title("|DFT| of the action chunk")
    right.set_title("distance left to the final chunk (1 = noise, 0 = final)")
    for ax in (left, right):
        ax.set_xlabel("frequency (cycles per chunk)")
        ax.set_xticks(sorted(table.frequency.unique()))
        ax.grid(alpha=0.3)
    right.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
