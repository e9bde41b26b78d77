"""RL expert trainings of one task side by side: success on the selection layouts and the mean training
return against environment steps, one line per training, labelled with its steps and wall time. A
training still under way is read from its checkpoint.json (its curve so far), a finished one from
expert.json.

    python scripts/expert_curves.py --out results/rl_experts/adroit/pen_curves.png \
        PPO=results/rl_experts/adroit/pen SAC=runs/experts/adroit/pen TQC=runs/experts_tqc/adroit/pen
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

from experts.sb3_rl import ExpertFolder, SuccessPoint
from harness.atomic import write_atomic
from harness.errors import HarnessError, run_reporting_errors
from harness.schema import from_mapping


@dataclass(frozen=True)
class Training:
    label: str
    curve: tuple[SuccessPoint, ...]
    seconds: float
    finished: bool

    @classmethod
    def read(cls, label: str, path: Path) -> Training:
        """Its curve from checkpoint.json's state where it can resume (a training under way, or one that may
        go on past its expert: the checkpoint's curve is the longer), else from expert.json. Only the curve
        is read: a record from before files were hashed still plots."""
        folder = ExpertFolder(path)
        unplottable = "it cannot be plotted"  # read_json's default advice is the trainer's (--restart)
        if folder.state.exists():
            values = folder.read_json(folder.state, "an RL training's checkpoint", unplottable)
            values = values.get("state") if isinstance(values, dict) else None
            values = values if isinstance(values, dict) else {}
            where, points, seconds, finished = folder.state, values.get("curve"), values.get("seconds"), False
        elif folder.record.exists():
            values = folder.read_json(folder.record, "an RL expert's record", unplottable)
            values = values if isinstance(values, dict) else {}
            where, points = folder.record, values.get("success_curve")
            seconds, finished = values.get("train_seconds"), bool(values.get("finished"))
        else:
            raise HarnessError(f"{path} holds no expert.json or checkpoint.json: not an RL expert's folder")
        if not isinstance(points, list) or not points or not isinstance(seconds, (int, float)):
            raise HarnessError(f"{where} has no success curve and training time")
        curve = tuple(from_mapping(SuccessPoint, point, f"{where}, success curve") for point in points)
        return cls(label, curve, float(seconds), finished)


def plot(trainings: list[Training], title: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (success_axis, return_axis) = plt.subplots(1, 2, figsize=(10, 3.4))
    for training in trainings:
        steps = [point.steps for point in training.curve]
        label = (f"{training.label} ({steps[-1] / 1e6:.1f} M steps, {training.seconds / 60:.0f} min"
                 f"{'' if training.finished else ', resumable'})")
        success_axis.plot(steps, [100 * point.success for point in training.curve], marker="o", label=label)
        returns = [(point.steps, point.train_return) for point in training.curve if point.train_return is not None]
        return_axis.plot([s for s, _ in returns], [r for _, r in returns], marker=".", label=training.label)
    success_axis.set(xlabel="environment steps", ylabel="success on the selection layouts (%)", ylim=(-2, 102))
    return_axis.set(xlabel="environment steps", ylabel="mean training return")
    for axis in (success_axis, return_axis):
        axis.grid(alpha=0.3)
    success_axis.legend(fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    write_atomic(out, lambda tmp: figure.savefig(tmp, dpi=120, format="png"))
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("trainings", nargs="+", metavar="LABEL=FOLDER")
    parser.add_argument("--out", required=True, type=Path, help="the figure (.png)")
    parser.add_argument("--title", default="RL experts")
    args = parser.parse_args()
    pairs = [item.split("=", 1) for item in args.trainings]
    if any(len(pair) != 2 or not all(pair) for pair in pairs):
        raise HarnessError(f"each training is LABEL=FOLDER, got {' '.join(args.trainings)}")
    if args.out.suffix != ".png":
        raise HarnessError(f"--out should be a .png, got {args.out}")
    trainings = [Training.read(label, Path(folder)) for label, folder in pairs]
    plot(trainings, args.title, args.out)
    print(json.dumps({t.label: {"steps": t.curve[-1].steps, "minutes": round(t.seconds / 60, 1),
                              "best_success": max(p.success for p in t.curve)} for t in trainings}))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_reporting_errors(main)
