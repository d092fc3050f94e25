"""Pictures of the decomposition: shelf and poses coloured by subspace (paper Figs. 1, 11-13)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hap_gym.config.spec import EnvSpec
from hap_gym.hap.decomposition import Decomposition
from hap_gym.scene.layout import shelf_boxes
from hap_gym.viz.style import SUBSPACE_PALETTE


def plot_decomposition(spec: EnvSpec, dec: Decomposition, out: Path) -> Path:
    """Front and side views of the shelf, poses coloured by their first subspace (grey: none),
    in the traces' subspace colours.

    Subspaces overlap (a pose can be mapped in several), so the legend gives both numbers: the
    poses a subspace maps (the README's sizes) and the poses drawn in its colour, those it maps
    first. A subspace no motion from home reaches (the `subspace_reachable` stat) is drawn
    with crosses and marked unreachable."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    pos = dec.poses[:, :3, 3]
    first = np.full(len(pos), -1)
    for k in range(dec.n_subspaces - 1, -1, -1):
        first[dec.mapped(k)] = k
    reach = dec.subspace_reachable.tolist()
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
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
            cut = reach is not None and k < len(reach) and not reach[k]
            ax.scatter(
                pos[sel, i],
                pos[sel, j],
                s=30 if cut else 14,
                marker="x" if cut else "o",
                color=np.array(SUBSPACE_PALETTE[k % len(SUBSPACE_PALETTE)]) / 255,
                label=f"S{k}: {len(dec.mapped(k))} mapped, {int(sel.sum())} drawn{base}"
                + (" — UNREACHABLE from home" if cut else ""),
            )
        ax.set_xlabel("xyz"[i] + " (m)")
        ax.set_ylabel("xyz"[j] + " (m)")
        ax.set_title(f"{spec.name}: {names}")
        ax.set_aspect("equal")
        ax.autoscale()
    axes[0].legend(
        loc="upper left",
        fontsize=8,
        bbox_to_anchor=(0, -0.12),
        ncol=2,
        title="subspace: poses it maps, poses drawn in its colour (those it maps first)",
        title_fontsize=8,
    )
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
