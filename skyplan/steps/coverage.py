"""`skyplan coverage`: coverage and reconstructability of ``WS/viewpoints.json`` on the fused
mesh and the ground truth (:func:`skyplan.geometry.coverage.coverage_on_mesh`) into
``WS/coverage/``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.meshes import read_mesh
from skyplan.geometry.coverage import coverage_on_mesh
from skyplan.pipeline import record
from skyplan.scenes import read_gt_labels
from skyplan.workspace import Workspace, atomic_dir, read_json, write_json


def _read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    return read_mesh(path, "mesh", "rerun the step that wrote it")


def heatmap(path, samples: dict[str, np.ndarray], title: str, k: int) -> None:
    """PNG: views from above, below, south and west of the samples coloured by view count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p, c = samples["points"], np.minimum(samples["count"], 2 * k)
    fig, axes = plt.subplots(1, 4, figsize=(20, 5))
    panels = [(0, 1, 2, 1, "from above (x, y)"), (0, 1, 2, -1, "from below (x, y)"),
              (0, 2, 1, -1, "from the south (x, z)"), (1, 2, 0, -1, "from the west (y, z)")]
    for ax, (i, j, depth, sgn, name) in zip(axes, panels, strict=True):
        o = np.argsort(sgn * p[:, depth])                # nearest to the viewer drawn last
        sc = ax.scatter(p[o, i], p[o, j], c=c[o], s=2, cmap="viridis", vmin=0, vmax=2 * k)
        ax.set_aspect("equal")
        ax.set_title(name)
    fig.colorbar(sc, ax=axes, label=f"valid views (clipped at {2 * k})")
    fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)


@dataclass
class CoverageResult:
    report: dict[str, Any]


def run(ws: Workspace, cfg: SkyplanConfig | None = None) -> CoverageResult:
    """Write ``WS/coverage/report.json`` and heat-maps for the fused (and GT) surface."""
    started = time.time()
    cfg = cfg or ws.load_config()
    vs = ws.load_viewpoints()
    if not ws.voxel_mesh.exists():
        raise InputError("missing fused mesh", str(ws.voxel_mesh), "run `skyplan fuse` first")
    surfaces: dict[str, Any] = {}
    pngs: dict[str, dict] = {}
    v, t = _read_mesh(ws.voxel_mesh)
    s = coverage_on_mesh(v, t, None, None, vs, cfg, return_samples=True)
    pngs["fused"] = s.pop("_samples")
    surfaces["fused"] = s
    inputs = [ws.viewpoints, ws.voxel_mesh]
    if ws.gt_mesh.exists():
        gv, gt = _read_mesh(ws.gt_mesh)
        labels = names = None
        if ws.gt_labels.exists():
            labels = read_gt_labels(ws, len(gt))
            inputs.append(ws.gt_labels)
        if ws.scene_info.exists():
            names = read_json(ws.scene_info, "scene info").get("label_names")
            inputs.append(ws.scene_info)
        vm = None
        if ws.occupancy.exists():
            vm = ws.load_voxel_map()
            inputs.append(ws.occupancy)
        s = coverage_on_mesh(gv, gt, labels, names, vs, cfg, return_samples=True, vm=vm)
        pngs["gt"] = s.pop("_samples")
        surfaces["gt"] = s
        inputs.append(ws.gt_mesh)
    report = {"viewpoints": len(vs.viewpoints), "source": vs.source, "surfaces": surfaces}
    with atomic_dir(ws.coverage_dir) as tmp:
        write_json(tmp / ws.coverage_report.name, report)
        for name, smp in pngs.items():
            heatmap(tmp / ws.coverage_heatmap(name).name, smp,
                    f"{name} surface: {surfaces[name]['frac_ge3']:.1%} with ≥ "
                    f"{cfg.planning.min_views} views ({vs.source})", cfg.planning.min_views)
    record(ws, "coverage", cfg, started, inputs=inputs)
    return CoverageResult(report=report)
