"""Pictures of the decomposition: shelf and poses coloured by subspace (paper Figs. 1, 11-13)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hap_gym.config.spec import EnvSpec
from hap_gym.hap.roadmap import Decomposition
from hap_gym.scene.layout import shelf_boxes


def plot_decomposition(spec: EnvSpec, dec: Decomposition, out: Path) -> Path:
    """Front and side views of the shelf, poses coloured by their first subspace (grey: none)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    pos = dec.poses[:, :3, 3]
    first = np.full(len(pos), -1)
    for k in range(dec.n_subspaces - 1, -1, -1):
        first[dec.mapped(k)] = k
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    cmap = plt.get_cmap("tab10")
    for ax, (i, j, names) in zip(
        axes, [(1, 2, "yz (front view)"), (0, 2, "xz (side view)")], strict=True
    ):
        for b in shelf_boxes(spec.shelf):
            ax.add_patch(
                Rectangle(
                    (b.center[i] - b.half[i], b.center[j] - b.half[j]),
                    2 * b.half[i],
                    2 * b.half[j],
                    color="tan",
                    alpha=0.5,
                    lw=0,
                )
            )
        m = first < 0
        ax.scatter(pos[m, i], pos[m, j], s=10, c="lightgrey", label="no subspace")
        for k in range(dec.n_subspaces):
            sel = first == k
            base = f", base {int(dec.base_index[k])}" if spec.mobile else ""
            ax.scatter(
                pos[sel, i],
                pos[sel, j],
                s=14,
                color=cmap(k % 10),
                label=f"subspace {k} ({int(sel.sum())}{base})",
            )
        ax.set_xlabel("xyz"[i] + " (m)")
        ax.set_ylabel("xyz"[j] + " (m)")
        ax.set_title(f"{spec.name}: {names}")
        ax.set_aspect("equal")
        ax.autoscale()
    axes[0].legend(loc="upper left", fontsize=8, bbox_to_anchor=(0, -0.12), ncol=3)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
