"""`harness collect --preview`: one PNG showing what a dataset holds for its first frame: RGB,
depth, and each point-cloud crop variant, so a user can see what the crop keeps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.atomic import write_atomic
from harness.data.demo_store import POINT_CLOUD_PREFIX, DemoDataset


def write_preview(dataset: DemoDataset, out: Path, frame: int = 0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    clouds = [k for k in dataset.keys() if k.startswith(POINT_CLOUD_PREFIX)]
    fig = plt.figure(figsize=(4 * (2 + len(clouds)), 4))
    ax = fig.add_subplot(1, 2 + len(clouds), 1)
    ax.imshow(dataset.read("rgb", frame, frame + 1)[0])
    ax.set_title(f"rgb, frame {frame}")
    ax.axis("off")
    ax = fig.add_subplot(1, 2 + len(clouds), 2)
    depth = dataset.read("depth", frame, frame + 1)[0]
    shown = ax.imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
    fig.colorbar(shown, ax=ax, fraction=0.046, label="m")
    ax.set_title("depth (white: no return)")
    ax.axis("off")
    for i, key in enumerate(clouds):
        points = dataset.read(key, frame, frame + 1)[0]
        ax = fig.add_subplot(1, 2 + len(clouds), 3 + i, projection="3d")
        ax.scatter(points[:, 0], points[:, 1], points[:, 2], c=points[:, 2], s=2, cmap="viridis")
        ax.set_title(f"{key[len(POINT_CLOUD_PREFIX):]} crop: {len(np.unique(points, axis=0))} points")
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        ax.view_init(elev=25, azim=-60)
    fig.suptitle(f"{dataset.attrs.get('suite')}/{dataset.attrs.get('task')}: {dataset.path.name}")
    fig.tight_layout()
    write_atomic(out, lambda tmp: fig.savefig(tmp, dpi=100))
    plt.close(fig)
    return out
