"""`harness analyze reliance --run DIR`: which of its inputs a finished run's policy reads.

Training's probe (harness.evaluate.vision) shuffles every visual key at once. This analysis takes
the run's final weights and the same held-out windows, derangements, noise and timesteps, and
shuffles each observation key on its own (RGB, depth, point cloud, proprioception), then all visual
keys together, which must give back the run's last recorded probe (it is checked, and said). So it
tells whether an RGB-D policy reads its depth, its colour or both, and how much the proprioception it
was p-masked against still carries. Written to the run's `reliance_by_input.json` (a record file:
`harness export` copies it); a table is printed.
"""

from __future__ import annotations

import math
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


def analyze_reliance(run: Path, device: str = "cpu") -> InputReliance:
    from harness import provenance
    from harness.data.demo_store import DemoDataset
    from harness.devices import resolve_device
    from harness.evaluate.vision import HeldOutWindows, shuffle_reliance
    from harness.report.markdown import to_markdown
    from harness.runs import dataset_location, load_finished

    torch_device = resolve_device(device)
    finished = load_finished(run, torch_device)
    record, policy, config = finished.record, finished.policy, finished.config
    probe = config.vision_probe
    if probe is None or record.vision_dataset is None:
        raise HarnessError(f"{run}: its budget measured no vision reliance, so it names no held-out demos to probe on")
    location = dataset_location(finished.run_dir, record.vision_dataset)
    if not location.exists():
        raise HarnessError(f"{run}: its held-out demos are not at {location} (collected by `harness run` on "
                           "this machine; run it again to collect them)")
    held_out = DemoDataset(location)
    if held_out.content_hash != record.vision_dataset.content_hash:
        raise HarnessError(f"{location} is not the store this run was probed on (hash {held_out.content_hash[:12]}, "
                           f"the record's {record.vision_dataset.content_hash[:12]})")
    windows = HeldOutWindows.from_dataset(held_out, config.horizons, policy.obs_keys, probe)
    rows, loss_true = [], math.nan
    for keys in key_groups(policy.obs_keys, policy.visual_keys):
        shuffled = shuffle_reliance(policy, windows, probe, keys, torch_device)
        loss_true = shuffled.loss_true
        rows.append(KeysShuffled(keys, shuffled.reliance, shuffled.reliance_std, shuffled.reliance_by_stage))
    final = record.vision_final
    result = InputReliance(final.epoch if final else config.epochs, final.step if final else 0, len(windows),
                           probe.shuffles, held_out.content_hash, loss_true, tuple(rows),
                           final.reliance if final else None, provenance.code_sha(), str(torch_device))
    out = finished.run_dir.reliance_by_input
    write_json_atomic(out, result.to_json())
    identity = record.identity
    print(f"{identity.task} {identity.policy} seed {identity.seed}: loss's rise with each input shuffled across "
          f"{len(windows)} held-out windows ({probe.shuffles} derangements), final weights")
    import pandas as pd

    table = pd.DataFrame([{"shuffled": " + ".join(r.keys), "reliance": f"{r.reliance:+.3f} ± {r.reliance_std:.3f}",
                           "by stage": " / ".join(f"{v:+.2f}" for v in r.reliance_by_stage) or "—"} for r in rows])
    print(to_markdown(table))
    visual = next((r for r in rows if tuple(r.keys) == tuple(policy.visual_keys)), None)
    if final is not None and visual is not None:
        same = abs(visual.reliance - final.reliance) <= SAME_PROBE_TOLERANCE * max(1.0, abs(final.reliance))
        print(f"all visual keys: {visual.reliance:+.4f}; training's last probe: {final.reliance:+.4f} "
              f"({'the same' if same else 'NOT the same: the weights or the windows differ'})")
    print(f"wrote {out}")
    return result
