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


def splat(u: np.ndarray, v: np.ndarray, depth: np.ndarray, value: np.ndarray, px: int
          ) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Z-buffered raster of points (u, v) at most ``px`` pixels along its longer side: each
    pixel holds the value of its point nearest the viewer (largest ``depth``), NaN where no
    point falls; returns (image, extent) for ``imshow(origin="lower")``."""
    lo_u, hi_u, lo_v, hi_v = u.min(), u.max(), v.min(), v.max()
    cell = max(hi_u - lo_u, hi_v - lo_v, 1e-9) / px
    nu = max(1, int(np.ceil((hi_u - lo_u) / cell - 1e-9)))
    nv = max(1, int(np.ceil((hi_v - lo_v) / cell - 1e-9)))
    iu = np.minimum(((u - lo_u) / cell).astype(np.int64), nu - 1)
    iv = np.minimum(((v - lo_v) / cell).astype(np.int64), nv - 1)
    flat = iv * nu + iu
    o = np.lexsort((-depth, flat))                     # per pixel, the nearest point first
    first = o[np.r_[True, flat[o][1:] != flat[o][:-1]]]
    img = np.full(nv * nu, np.nan)
    img[flat[first]] = value[first]
    return img.reshape(nv, nu), (lo_u, lo_u + nu * cell, lo_v, lo_v + nv * cell)


def heatmap(path, samples: dict[str, np.ndarray], title: str, k: int, px: int = 160) -> None:
    """PNG: views from above, below, south and west of the samples coloured by view count
    (each panel a z-buffered raster of the samples, ``px`` pixels along its longer side)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p, c = samples["points"], np.minimum(samples["count"], 2 * k).astype(float)
    fig, axes = plt.subplots(1, 4, figsize=(20, 5))
    panels = [(0, 1, 2, 1, "from above (x, y)"), (0, 1, 2, -1, "from below (x, y)"),
              (0, 2, 1, -1, "from the south (x, z)"), (1, 2, 0, -1, "from the west (y, z)")]
    im = None
    for ax, (i, j, depth, sgn, name) in zip(axes, panels, strict=True):
        if len(p):
            img, ext = splat(p[:, i], p[:, j], sgn * p[:, depth], c, px)
            im = ax.imshow(img, origin="lower", extent=ext, cmap="viridis", vmin=0,
                           vmax=2 * k, interpolation="nearest")
        ax.set_aspect("equal")
        ax.set_title(name)
    if im is not None:
        fig.colorbar(im, ax=axes, label=f"valid views (clipped at {2 * k})")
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
