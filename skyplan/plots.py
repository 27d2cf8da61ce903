"""Plots of `skyplan compare`: error distributions on one axis (as the paper's Fig. 10b) and
coverage heat-maps of the same scene side by side."""

from __future__ import annotations

from pathlib import Path

import numpy as np

HEAT_SAMPLES = 6000


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_errors(summaries, path: Path) -> Path | None:
    """Distance-to-ground-truth distributions of every evaluated workspace on one axis."""
    have = [s for s in summaries if s.histogram and len(s.histogram["counts"])]
    if not have:
        return None
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(7, 4))
    for s in have:
        edges = np.asarray(s.histogram["bin_edges_m"], float) * 1000.0
        counts = np.asarray(s.histogram["counts"], float)
        if len(edges) != len(counts) + 1 or counts.sum() <= 0:
            continue
        frac = counts / counts.sum()
        ax.stairs(frac, edges, label=f"{s.name} ({s.source or '?'})", linewidth=1.6)
    ax.set_xlabel("distance to ground truth (mm)")
    ax.set_ylabel("fraction of reconstructed points")
    ax.set_title("Reconstruction error distribution")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    from skyplan.workspace import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path


def heat_data(summary, n: int = HEAT_SAMPLES) -> dict | None:
    """Per-sample view counts of a workspace's viewpoints on its ground-truth structure (not the
    ground), by the independent count of ``skyplan.geometry.viewcount`` — the same samples for
    every workspace of the scene (seeded by ``cfg.seed``)."""
    if summary.heat is not None:
        return summary.heat
    from skyplan.geometry.sampling import sample_mesh_area
    from skyplan.geometry.viewcount import view_counts
    from skyplan.geometry.visibility import raycasting_scene
    from skyplan.scenes import HIDDEN_LABELS, load_scene
    from skyplan.workspace import Workspace

    ws = Workspace(summary.path)
    if not ws.gt_mesh.exists() or not ws.viewpoints.exists():
        return None
    cfg = ws.load_config()
    sc = load_scene(ws)
    v, t, labels, names = sc.vertices, sc.triangles, sc.labels, list(sc.label_names)

    skip = [names.index(n) for n in ("ground", *HIDDEN_LABELS) if n in names]
    mask = ~np.isin(labels, skip)
    if "ground" not in names:
        mask &= v[t].max(axis=1)[:, 2] > cfg.baseline.ground_threshold_m
    pts, _, nrm, _ = sample_mesh_area(v, t[mask], n, cfg.seed)
    vs = ws.load_viewpoints()
    cam = vs.camera
    pl = cfg.planning
    counts = view_counts(pts, nrm, vs.positions, np.array([x.yaw_deg for x in vs.viewpoints]),
                         np.array([x.pitch_deg for x in vs.viewpoints]), cam.fx_px, cam.fy_px,
                         cam.width_px, cam.height_px,
                         cam.distance_for_gsd(pl.gsd_m * pl.gsd_max_factor),
                         pl.incidence_max_deg, raycasting_scene(v, t))
    summary.heat = {"points": pts, "views": counts.astype(float)}
    return summary.heat


def plot_coverage(summaries, path: Path) -> Path | None:
    """Heat-maps side by side: ground-truth structure samples coloured by their number of views,
    seen from above (south-west) and from below (north-east, where eave undersides show)."""
    data = [(s, heat_data(s)) for s in summaries]
    data = [(s, h) for s, h in data if h is not None]
    if not data:
        return None
    plt = _mpl()
    k = len(data)
    fig = plt.figure(figsize=(4.6 * k + 1.2, 8.4))
    vmax = 6
    sc = None
    for i, (s, h) in enumerate(data):
        p, c = h["points"], np.minimum(h["views"], vmax)
        for row, (elev, azim, label) in enumerate(((25, -60, "from above"),
                                                   (-20, 120, "from below"))):
            ax = fig.add_subplot(2, k, row * k + i + 1, projection="3d")
            sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=c, cmap="inferno", vmin=0, vmax=vmax,
                            s=3, linewidths=0, depthshade=False)
            ax.view_init(elev=elev, azim=azim)
            ax.set_box_aspect(np.ptp(p, axis=0) + 1e-6, zoom=1.3)
            ax.set_axis_off()
            if row == 0:
                ax.set_title(f"{s.name} ({s.source or '?'})\n"
                             f"{100 * np.mean(h['views'] >= 3):.0f} % of the structure with "
                             ">= 3 views", fontsize=9)
            else:
                ax.set_title(label, fontsize=8)
    if sc is not None:
        cb = fig.colorbar(sc, ax=fig.axes, shrink=0.5, pad=0.02)
        cb.set_label(f"views (capped at {vmax})")
    from skyplan.workspace import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path
