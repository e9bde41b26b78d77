"""`harness analyze reliance --run DIR`: which of its inputs a finished run's policy reads.

Training's probe (harness.evaluate.vision) shuffles every visual key at once. This analysis takes
the run's final weights and the same held-out windows, derangements, noise and timesteps, and
shuffles each observation key on its own (RGB, depth, point cloud, proprioception), then all visual
keys together, which must give back the run's last recorded probe: where it does not (another device
draws other noise; the policy's code or the trainer changed since), nothing is written. So it
tells whether an RGB-D policy reads its depth, its colour or both, and how much the proprioception it
was p-masked against still carries. Written to the run's `reliance_by_input.json` (a record file:
`harness export` copies it); a table is printed.
"""

from __future__ import annotations

from pathlib import Path

from harness.atomic import write_json_atomic
from harness.errors import HarnessError
from harness.runs import InputReliance, KeysShuffled

# The run's last probe and this analysis's all-visual row measure the same thing on the same windows;
# they may differ only by float noise (another torch build or thread count orders sums differently).
SAME_PROBE_TOLERANCE = 1e-4


def key_groups(obs_keys: tuple[str, ...], visual_keys: tuple[str, ...]) -> list[tuple[str, ...]]:
    """Each observation key alone, then the visual keys together where there are several."""
    groups = [(key,) for key in obs_keys]
    if len(visual_keys) > 1:
        groups.append(tuple(visual_keys))
    return groups


def analyze_reliance(run: Path, device: str | None = None) -> InputReliance:
    """See the module docstring; `device` defaults to the one the run trained on (the probe's noise
    and timesteps are drawn there: another device draws others)."""
    from harness import provenance
    from harness.devices import analysis_device
    from harness.evaluate.vision import HeldOutWindows, shuffle_reliance
    from harness.policy_factory import policy_source_hash
    from harness.runs import finished_record, load_finished

    record = finished_record(run)  # a missing or unfinished run: refused before anything else
    if record.config.vision_probe is None or record.vision_dataset is None or not record.vision:
        raise HarnessError(f"{run}: its training measured no vision reliance, so it names no held-out demos to "
                           "probe on and no probe to check against")
    torch_device = analysis_device(run, record.device, device)
    finished = load_finished(run, torch_device)
    record, policy, config = finished.record, finished.policy, finished.config
    probe, final = config.vision_probe, record.vision_final
    held_out = finished.held_out_demos()
    windows = HeldOutWindows.from_dataset(held_out, config.horizons, policy.obs_keys, probe)
    groups = key_groups(policy.obs_keys, policy.visual_keys)
    shuffled = shuffle_reliance(policy, windows, probe, groups, torch_device)
    rows = [KeysShuffled(keys, s.reliance, s.reliance_std, s.reliance_by_stage)
            for keys, s in zip(groups, shuffled, strict=True)]
    visual = next((r for r in rows if r.keys == tuple(policy.visual_keys)), None)
    if visual is not None and not same_probe(visual.reliance, final.reliance):
        causes = [] if str(torch_device) == record.device else [
            f"analysed on {torch_device}, trained on {record.device}"]
        if record.policy_source_hash and policy_source_hash(config.policy) != record.policy_source_hash:
            causes.append("the policy's code changed since training")
        raise HarnessError(f"{run}: with every visual input shuffled the final weights read {visual.reliance:+.4f}, "
                           f"training's last probe {final.reliance:+.4f}; not the same measure, so nothing is written"
                           f" ({'; '.join(causes) or 'the weights, windows or trainer differ'})")
    result = InputReliance(final.epoch, final.step, len(windows), probe.shuffles, held_out.content_hash,
                           shuffled[0].loss_true,
                           tuple(rows), final.reliance, provenance.code_sha(), str(torch_device))
    out = finished.run_dir.reliance_by_input
    write_json_atomic(out, result.to_json())
    _print_rows(result, record.identity)
    if visual is not None:
        print(f"all visual inputs: {visual.reliance:+.4f}, as training's last probe ({final.reliance:+.4f})")
    print(f"wrote {out}")
    return result


def same_probe(analysed: float, recorded: float) -> bool:
    return abs(analysed - recorded) <= SAME_PROBE_TOLERANCE * max(1.0, abs(recorded))


def _print_rows(result: InputReliance, identity) -> None:
    import pandas as pd

    from harness.report.markdown import to_markdown

    print(f"{identity.task} {identity.policy} seed {identity.seed}: the held-out loss's rise with each input "
          f"shuffled across {result.windows} windows ({result.shuffles} derangements), final weights")
    rows = [{"shuffled": " + ".join(r.keys), "reliance": f"{r.reliance:+.3f} ± {r.reliance_std:.3f}",
             "by stage": " / ".join(f"{v:+.2f}" for v in r.reliance_by_stage) or "—"} for r in result.rows]
    print(to_markdown(pd.DataFrame(rows)))
