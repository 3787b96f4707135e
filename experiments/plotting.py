"""Figures of rollouts over the LASA demonstrations, on the plane and on the sphere (matplotlib, off the hot path)."""

import numpy as np

DEMO_COLOUR, DEMO_START_COLOUR, RANDOM_START_COLOUR = "black", "tab:blue", "tab:orange"
DEMO_START_LEGEND = "black: demonstrations, blue: rollouts from the demonstrations' starts"
LEGEND = DEMO_START_LEGEND + ", orange: from random starts"


def add_axes(fig, nrows: int, ncols: int, index: int, variant: str):
    """A subplot for one variant: equal-aspect axes on R^2, the upper hemisphere seen from the pole on S^2."""
    if variant == "euclidean":
        ax = fig.add_subplot(nrows, ncols, index)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        return ax
    ax = fig.add_subplot(nrows, ncols, index, projection="3d")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(0, np.pi / 2.2, 20))
    ax.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.88", linewidth=0.4)
    ax.view_init(elev=90, azim=-90)  # the LASA projection is centred on the north pole
    ax.set_box_aspect((1, 1, 0.5))
    ax.set_axis_off()
    return ax


def draw_rollouts(ax, demonstrations: np.ndarray, demo_start_paths, random_start_paths) -> None:
    """Demonstrations (n_demos, T, D) in black, rollouts from their starts in blue and from random starts in orange."""
    for demo in demonstrations:
        ax.plot(*np.asarray(demo).T, color=DEMO_COLOUR, linewidth=1.2)
    for paths, colour in ((random_start_paths, RANDOM_START_COLOUR), (demo_start_paths, DEMO_START_COLOUR)):
        for path in paths:
            ax.plot(*np.asarray(path).T, color=colour, linewidth=0.9, alpha=0.85)
