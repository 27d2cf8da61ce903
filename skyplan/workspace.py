"""The one place that knows every artifact path of a workspace; atomic writes; manifests.

A workspace is a plain folder::

    WS/skyplan.yaml            resolved configuration (every key)
    WS/scene/                  ground truth: gt_mesh.ply, gt_labels.npy, scene.json
    WS/scan/                   depth frames: frames.json + depth/NNNNNN.png
    WS/voxels/                 tsdf.npz, surface.ply, mesh.ply, occupancy.npz
    WS/viewpoints.json/.csv    best-coverage viewpoints
    WS/coverage/               coverage report, heat-map
    WS/assignment.json         drone -> viewpoints
    WS/routes.json             per-drone sorties and waypoints
    WS/planned/                the planned photos as a COLMAP text model (route)
    WS/validation.json         independent safety check of routes.json
    WS/missions/               flight files per drone and sortie
    WS/images/                 photos (JPEG + EXIF), poses.json, planned COLMAP model
    WS/sfm/                    COLMAP database and model, points.ply
    WS/eval/                   report.json, plots, error cloud
    WS/report.html, plan.ply   3D plan report and frusta + routes for any viewer (report)
    WS/manifests/STEP.json     what each step consumed and produced

Every write goes to a temporary name in the same folder and is renamed into place, so
an interrupted or failed step leaves the previous output untouched.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from skyplan import __version__
from skyplan.config import SkyplanConfig, load_config, save_config
from skyplan.errors import InputError

CONFIG_NAME = "skyplan.yaml"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary file path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix + ".tmp",
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o644 & ~_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; swap it in for ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o755 & ~_umask())
        old = None
        if path.exists():
            old = path.with_name(f".{path.name}.old.{os.getpid()}")
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def write_text(path: str | Path, text: str) -> None:
    """Atomically write a text file."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | Path, data: Any) -> None:
    """Atomically write JSON (NaN is refused: JSON has none)."""
    write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def read_json(path: str | Path, what: str = "file") -> Any:
    """Read JSON, turning a missing or broken file into one clear error."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"missing {what}", str(path), "run the step that writes it first")
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"unreadable {what} ({err})", str(path),
                         "rerun the step that writes it") from err


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file, or of a folder's files (names and contents, sorted)."""
    path = Path(path)
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode())
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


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
        if not self.config_path.exists():
            raise InputError("not a skyplan workspace (no skyplan.yaml)", str(self.root),
                             "create one with `skyplan init`")
        return load_config(self.config_path)

    def save_config(self, cfg: SkyplanConfig) -> None:
        write_text(self.config_path, save_config(cfg))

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
    def coverage_dir(self) -> Path:
        return self.root / "coverage"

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
        """Reconstructed point cloud (dense when MVS ran, else the sparse points)."""
        return self.sfm_dir / "points.ply"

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

    # manifests -----------------------------------------------------------------------
    @property
    def manifests_dir(self) -> Path:
        return self.root / "manifests"

    def manifest_path(self, step: str) -> Path:
        return self.manifests_dir / f"{step}.json"

    def rel(self, path: Path) -> str:
        return str(Path(path).relative_to(self.root))

    def write_manifest(self, step: str, cfg: SkyplanConfig, sections: tuple[str, ...],
                       inputs: list[Path], outputs: list[Path], started: float,
                       extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Record what a step consumed and produced, so `run` can tell stale from fresh."""
        manifest = {
            "step": step,
            "version": __version__,
            "config_digest": cfg.digest(*sections),
            "config_sections": list(sections),
            "inputs": {self.rel(p): file_digest(p) for p in inputs if Path(p).exists()},
            "outputs": {self.rel(p): file_digest(p) for p in outputs if Path(p).exists()},
            "wall_s": round(time.time() - started, 3),
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        if extra:
            manifest.update(extra)
        write_json(self.manifest_path(step), manifest)
        return manifest

    def read_manifest(self, step: str) -> dict[str, Any] | None:
        path = self.manifest_path(step)
        if not path.exists():
            return None
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError:
            return None

    def is_fresh(self, step: str, cfg: SkyplanConfig) -> bool:
        """True when the step's outputs exist and its inputs and config are unchanged."""
        man = self.read_manifest(step)
        if man is None or man.get("version") != __version__:
            return False
        if man.get("config_digest") != cfg.digest(*man.get("config_sections", [])):
            return False
        for group in ("inputs", "outputs"):
            for rel, digest in man.get(group, {}).items():
                p = self.root / rel
                if not p.exists() or file_digest(p) != digest:
                    return False
        return True
