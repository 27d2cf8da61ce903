"""The one place that knows every artifact path of a workspace; atomic writes; manifests.

A workspace is a plain folder::

    WS/skyplan.yaml            resolved configuration (every key)
    WS/scene/                  ground truth: gt_mesh.ply, gt_labels.npy, scene.json
    WS/scan/                   depth frames: frames.json + depth/NNNNNN.png (explore: plus
                               exploration.json, exploration.png)
    WS/voxels/                 tsdf.npz, surface.ply, mesh.ply, occupancy.npz
    WS/viewpoints.json/.csv    best-coverage viewpoints
    WS/viewpoints_map.npz      the occupancy map they were planned from, and
    WS/viewpoints_roadmap.npz  the roadmap edge tests of that map (incremental replan)
    WS/viewpoints_graph.npz    the view graph's surface points of that plan (same)
    WS/coverage/               coverage report, heat-map
    WS/assignment.json         drone -> viewpoints
    WS/routes.json             per-drone sorties and waypoints
    WS/planned/                the planned photos as a COLMAP text model (route)
    WS/validation.json         independent safety check of routes.json
    WS/missions/               flight files per drone and sortie
    WS/images/                 photos (JPEG + EXIF), poses.json, planned COLMAP model
    WS/sfm/                    COLMAP database and model, points.ply, dense.ply, mesh.ply
    WS/sfm.failed/             database and COLMAP log of a failed reconstruct
    WS/eval/                   report.json, plots, error cloud
    WS/report.html, plan.ply   3D plan report and frusta + routes for any viewer (report)
    WS/manifests/STEP.json     what each step consumed and produced
    WS/logs/STEP.log           the last run of each step (and COLMAP's own log)

A site adds (see docs/pipeline.md, "Sites and blocks")::

    WS/blocks.json             the partition into blocks (footprints, estimates)
    WS/blocks/<id>/            one ordinary workspace per block
    WS/schedule.json           three-stage pipeline timeline; schedule_gantt.png, schedule_n.png

Writes are atomic (:mod:`skyplan.fileio`); manifests are :mod:`skyplan.manifest`'s; which step
reads and writes which of these is the step table's (:data:`skyplan.pipeline.TABLE`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from skyplan.config import SkyplanConfig, load_config, save_config, with_overrides
from skyplan.errors import InputError
from skyplan.fileio import (  # re-exported: the writers most modules use with a Workspace
    atomic_dir,
    atomic_path,
    file_digest,
    json_text,
    read_json,
    read_json_bytes,
    recover_dir,
    remove_stale,
    write_json,
    write_text,
)

if TYPE_CHECKING:
    import numpy as np

    from skyplan.formats.roadmap import EdgeTests
    from skyplan.formats.routes import Assignment, Routes
    from skyplan.formats.viewpoints import ViewpointSet
    from skyplan.formats.voxels import VoxelMap

__all__ = ["Workspace", "atomic_dir", "atomic_path", "file_digest", "json_text", "read_json",
           "recover_dir", "remove_stale", "write_json", "write_text"]

CONFIG_NAME = "skyplan.yaml"


@dataclass(frozen=True)
class Workspace:
    """Paths of one workspace folder. Nothing else in skyplan builds artifact paths."""

    root: Path

    def __init__(self, root: str | Path):
        object.__setattr__(self, "root", Path(root))

    # configuration -------------------------------------------------------------------
    @property
    def config_path(self) -> Path:
        return self.root / CONFIG_NAME

    def load_config(self) -> SkyplanConfig:
        """The workspace config; first finishes interrupted writes (see :meth:`recover`)."""
        if not self.config_path.exists():
            raise InputError("not a skyplan workspace (no skyplan.yaml)", str(self.root),
                             "create one with `skyplan init`")
        self.recover()
        return load_config(self.config_path, allow_empty=False)

    def recover(self) -> list[Path]:
        """Remove temporary files left by killed steps and put back the last good folder of an
        interrupted swap (every step loads the config first, so this runs at each start)."""
        try:
            return remove_stale(self.root)
        except OSError:
            return []  # a read-only workspace: reads still work, writes report the error

    def save_config(self, cfg: SkyplanConfig) -> None:
        write_text(self.config_path, save_config(cfg))

    def override_config(self, values: dict[str, Any], source: str) -> SkyplanConfig:
        """The workspace config with command-line overrides (dotted keys; ``None`` values are
        options not given) applied and saved, so a later `skyplan run` keeps them."""
        cfg = self.load_config()
        values = {k: v for k, v in values.items() if v is not None}
        if not values:
            return cfg
        new = with_overrides(cfg, values, source)
        if new != cfg:
            self.save_config(new)
        return new

    # scene ---------------------------------------------------------------------------
    @property
    def scene_dir(self) -> Path:
        return self.root / "scene"

    @property
    def gt_mesh(self) -> Path:
        return self.scene_dir / "gt_mesh.ply"

    @property
    def gt_labels(self) -> Path:
        """Per-triangle region labels of the ground-truth mesh (int32 .npy)."""
        return self.scene_dir / "gt_labels.npy"

    @property
    def scene_info(self) -> Path:
        """Scene name, texture seed, label names, bounds (JSON)."""
        return self.scene_dir / "scene.json"

    # scan ----------------------------------------------------------------------------
    @property
    def scan_dir(self) -> Path:
        return self.root / "scan"

    @property
    def scan_frames(self) -> Path:
        return self.scan_dir / "frames.json"

    @property
    def exploration(self) -> Path:
        """Flown paths, coverage over time and stop reasons of `skyplan explore` (JSON)."""
        return self.scan_dir / "exploration.json"

    @property
    def exploration_plot(self) -> Path:
        """Coverage-over-time curve and top view of the exploration flights (PNG)."""
        return self.scan_dir / "exploration.png"

    # voxels --------------------------------------------------------------------------
    @property
    def voxels_dir(self) -> Path:
        return self.root / "voxels"

    @property
    def tsdf(self) -> Path:
        return self.voxels_dir / "tsdf.npz"

    @property
    def surface(self) -> Path:
        return self.voxels_dir / "surface.ply"

    @property
    def voxel_mesh(self) -> Path:
        return self.voxels_dir / "mesh.ply"

    @property
    def occupancy(self) -> Path:
        return self.voxels_dir / "occupancy.npz"

    # planning ------------------------------------------------------------------------
    @property
    def viewpoints(self) -> Path:
        return self.root / "viewpoints.json"

    @property
    def viewpoints_csv(self) -> Path:
        return self.root / "viewpoints.csv"

    @property
    def plan_map(self) -> Path:
        """Copy of the ``occupancy.npz`` the viewpoints were planned from: an incremental
        replan compares the new map with it."""
        return self.root / "viewpoints_map.npz"

    @property
    def plan_roadmap(self) -> Path:
        """The safe-space roadmap's edge tests on :attr:`plan_map` (reused by a replan)."""
        return self.root / "viewpoints_roadmap.npz"

    @property
    def plan_graph(self) -> Path:
        """The view graph's surface points of the plan on :attr:`plan_map` (a replan keeps
        those where the map did not change)."""
        return self.root / "viewpoints_graph.npz"

    @property
    def coverage_dir(self) -> Path:
        return self.root / "coverage"

    @property
    def coverage_report(self) -> Path:
        return self.coverage_dir / "report.json"

    def coverage_heatmap(self, surface: str) -> Path:
        """Heat-map of the views per sample of one surface (``gt``, ``fused``)."""
        return self.coverage_dir / f"heatmap_{surface}.png"

    @property
    def assignment(self) -> Path:
        return self.root / "assignment.json"

    @property
    def routes(self) -> Path:
        return self.root / "routes.json"

    @property
    def plan_model(self) -> Path:
        """The planned photos as a COLMAP text model, written by `route` (folder)."""
        return self.root / "planned"

    @property
    def plan_3d(self) -> Path:
        """Camera frusta and routes as a coloured PLY for any 3D viewer (`report`)."""
        return self.root / "plan.ply"

    @property
    def report(self) -> Path:
        """The self-contained HTML plan report (`report`)."""
        return self.root / "report.html"

    @property
    def validation(self) -> Path:
        return self.root / "validation.json"

    @property
    def missions_dir(self) -> Path:
        return self.root / "missions"

    @staticmethod
    def mission_file(folder: Path, fmt: str, stem: str, ext: str) -> Path:
        """One mission file inside an export folder: FOLDER/FORMAT/STEM.EXT."""
        return Path(folder) / fmt / f"{stem}{ext}"

    @staticmethod
    def fleet_file(folder: Path, ext: str) -> Path:
        """The fleet overview of an export folder: FOLDER/fleet.EXT (.kml, .geojson)."""
        return Path(folder) / f"fleet{ext}"

    @staticmethod
    def flight_card(folder: Path, ext: str) -> Path:
        """The pilot's flight card of an export folder: FOLDER/flight-card.EXT (.md, .html)."""
        return Path(folder) / f"flight-card{ext}"

    @staticmethod
    def missions_index(folder: Path) -> Path:
        """What an export folder holds (index.json)."""
        return Path(folder) / "index.json"

    # photos and model ----------------------------------------------------------------
    @property
    def images_dir(self) -> Path:
        return self.root / "images"

    @property
    def sfm_dir(self) -> Path:
        return self.root / "sfm"

    @property
    def sfm_failed_dir(self) -> Path:
        """What a failed reconstruct leaves to debug: database, pairs, COLMAP's log."""
        return self.root / "sfm.failed"

    @property
    def poses(self) -> Path:
        """Pose list of the captured photos (contract 9)."""
        return self.images_dir / "poses.json"

    @property
    def planned_model(self) -> Path:
        """Planned poses as a COLMAP text model (folder)."""
        return self.images_dir / "planned"

    @property
    def sfm_database(self) -> Path:
        return self.sfm_dir / "database.db"

    @property
    def sfm_model(self) -> Path:
        """The geo-registered sparse COLMAP model (binary; folder)."""
        return self.sfm_dir / "model"

    @property
    def sfm_points(self) -> Path:
        """The sparse SfM points (coloured)."""
        return self.sfm_dir / "points.ply"

    @property
    def sfm_dense(self) -> Path:
        """Dense coloured point cloud (CPU stereo or CUDA patch-match)."""
        return self.sfm_dir / "dense.ply"

    @property
    def sfm_mesh(self) -> Path:
        """Mesh of the dense model."""
        return self.sfm_dir / "mesh.ply"

    @property
    def sfm_report(self) -> Path:
        return self.sfm_dir / "report.json"

    @property
    def eval_dir(self) -> Path:
        return self.root / "eval"

    @property
    def eval_report(self) -> Path:
        return self.eval_dir / "report.json"

    @property
    def eval_histogram(self) -> Path:
        return self.eval_dir / "error_histogram.png"

    @property
    def eval_error_cloud(self) -> Path:
        return self.eval_dir / "error_cloud.ply"

    @property
    def eval_error_png(self) -> Path:
        """The error-coloured cloud rendered from above and two sides (paper Fig. 9c)."""
        return self.eval_dir / "error_cloud.png"

    # site --------------------------------------------------------------------------
    @property
    def blocks_index(self) -> Path:
        return self.root / "blocks.json"

    @property
    def blocks_dir(self) -> Path:
        return self.root / "blocks"

    def block(self, block_id: str) -> Workspace:
        """The workspace of one block of this site."""
        return Workspace(self.blocks_dir / block_id)

    @property
    def schedule(self) -> Path:
        return self.root / "schedule.json"

    @property
    def schedule_gantt(self) -> Path:
        return self.root / "schedule_gantt.png"

    @property
    def schedule_curve(self) -> Path:
        return self.root / "schedule_n.png"

    # manifests -----------------------------------------------------------------------
    @property
    def manifests_dir(self) -> Path:
        return self.root / "manifests"

    def manifest_path(self, step: str) -> Path:
        return self.manifests_dir / f"{step}.json"

    def rel(self, path: Path) -> str:
        return str(Path(path).relative_to(self.root))

    # logs ----------------------------------------------------------------------------
    @property
    def logs_dir(self) -> Path:
        return self.root / "logs"

    def log_path(self, step: str) -> Path:
        """The log of the last run of ``step`` (also COLMAP's: ``log_path("colmap")``)."""
        return self.logs_dir / f"{step}.log"

    # typed artifacts (OpenSfM's DataSet): the reader/writer of each file, at its path ------
    def load_viewpoints(self) -> ViewpointSet:
        from skyplan.formats.viewpoints import read_viewpoints

        return read_viewpoints(self.viewpoints)

    def save_viewpoints(self, vs: ViewpointSet) -> None:
        """``viewpoints.json`` and its CSV twin."""
        from skyplan.formats.viewpoints import write_viewpoints

        write_viewpoints(self.viewpoints, vs, self.viewpoints_csv)

    def load_assignment(self) -> Assignment:
        from skyplan.formats.routes import read_assignment

        return read_assignment(self.assignment)

    def load_routes(self) -> Routes:
        return self.load_routes_bytes()[0]

    def load_routes_bytes(self) -> tuple[Routes, bytes]:
        """The routes and the exact bytes they were parsed from (what a verdict's digest names)."""
        from skyplan.formats.routes import routes_from_dict

        data, raw = read_json_bytes(self.routes, "routes file", fix="run `skyplan route` first")
        return routes_from_dict(data, str(self.routes)), raw

    def save_routes(self, routes: Routes) -> None:
        from skyplan.formats.routes import write_routes

        write_routes(self.routes, routes)

    def load_plan_map(self) -> VoxelMap:
        """The occupancy map the current viewpoints were planned from."""
        from skyplan.formats.voxels import read_voxel_map

        return read_voxel_map(self.plan_map)

    def save_plan_map(self) -> None:
        """Keep a byte copy of the current ``occupancy.npz`` as the plan's map."""
        import shutil

        with atomic_path(self.plan_map) as tmp:
            shutil.copyfile(self.occupancy, tmp)

    def load_plan_roadmap(self, grid: VoxelMap) -> EdgeTests | None:
        """The roadmap edge tests run on ``grid`` (the plan map); None when unreadable."""
        from skyplan.formats.roadmap import read_edge_tests

        return read_edge_tests(self.plan_roadmap, grid) if self.plan_roadmap.exists() else None

    def save_plan_roadmap(self, tests: EdgeTests | None) -> None:
        from skyplan.formats.roadmap import EdgeTests, write_edge_tests

        write_edge_tests(self.plan_roadmap, tests or EdgeTests(None, 0, []))

    def load_plan_graph(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The plan's view-graph points and normals ((N, 3) each); None when unreadable."""
        from skyplan.formats.viewgraph import read_graph_points

        return read_graph_points(self.plan_graph) if self.plan_graph.exists() else None

    def save_plan_graph(self, points: np.ndarray, normals: np.ndarray) -> None:
        from skyplan.formats.viewgraph import write_graph_points

        write_graph_points(self.plan_graph, points, normals)

    def load_voxel_map(self) -> VoxelMap:
        """The occupancy map of ``fuse`` (states and clearance)."""
        from skyplan.formats.voxels import read_voxel_map

        return read_voxel_map(self.occupancy)
