"""The one place that knows every artifact path of a workspace; atomic writes; manifests.

A workspace is a plain folder::

    WS/skyplan.yaml            resolved configuration (every key)
    WS/scene/                  ground truth: gt_mesh.ply, gt_labels.npy, scene.json
    WS/scan/                   depth frames: frames.json + depth/NNNNNN.png (explore: plus
                               exploration.json, exploration.png)
    WS/voxels/                 tsdf.npz, surface.ply, mesh.ply, occupancy.npz
    WS/viewpoints.json/.csv    best-coverage viewpoints
    WS/coverage/               coverage report, heat-map
    WS/assignment.json         drone -> viewpoints
    WS/routes.json             per-drone sorties and waypoints
    WS/validation.json         independent safety check of routes.json
    WS/missions/               flight files per drone and sortie
    WS/images/                 photos (JPEG + EXIF), poses.json, planned COLMAP model
    WS/sfm/                    COLMAP database and model, points.ply, dense.ply, mesh.ply
    WS/sfm.failed/             database and COLMAP log of a failed reconstruct
    WS/eval/                   report.json, plots, error cloud
    WS/manifests/STEP.json     what each step consumed and produced

A site adds (see docs/pipeline.md, "Sites and blocks")::

    WS/blocks.json             the partition into blocks (footprints, estimates)
    WS/blocks/<id>/            one ordinary workspace per block
    WS/schedule.json           three-stage pipeline timeline; schedule_gantt.png, schedule_n.png

Every write goes to a temporary name in the same folder and is renamed into place, so
an interrupted or failed step leaves the previous output untouched.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import re
import shutil
import signal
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


# Temporary names: ".NAME.PID.XXXXXXXX[SUFFIX].tmp" (file or folder being written by process
# PID) and ".NAME.old" (the previous folder during a swap). Older releases wrote
# ".NAME.XXXXXXXX[SUFFIX].tmp" and ".NAME.old.PID"; both are recognised too.
_TMP_RE = re.compile(r"^\.(?P<name>.+?)\.(?:(?P<pid>\d+)\.)?[a-z0-9_]{8}(?:\.[^.]*)?\.tmp$")
_OLD_RE = re.compile(r"^\.(?P<name>.+)\.old(?:\.\d+)?$")
_fault_hits: dict[str, int] = {}


def _fault(point: str, path: Path) -> None:
    """Fault injection for the fault campaign (tests only): ``SKYPLAN_FAULT=POINT[#N]:ACTION``
    makes the N-th (default first) pass through ``point`` raise an OSError ``ACTION`` (ENOSPC,
    EROFS, EACCES, EIO) or kill the process (``kill``: SIGKILL, ``term``: SIGTERM)."""
    spec = os.environ.get("SKYPLAN_FAULT")
    if not spec:
        return
    want, _, action = spec.partition(":")
    name, _, nth = want.partition("#")
    if name != point:
        return
    _fault_hits[point] = _fault_hits.get(point, 0) + 1
    if _fault_hits[point] != int(nth or 1):
        return
    if action in ("kill", "term"):
        os.kill(os.getpid(), signal.SIGKILL if action == "kill" else signal.SIGTERM)
        time.sleep(5)  # the signal arrives before this returns
        return
    code = getattr(errno, action)
    raise OSError(code, os.strerror(code), str(path))


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def recover_dir(path: str | Path) -> None:
    """The recovery rule of the folder swap, applied before any new write of ``path``.

    A ``.NAME.old`` beside ``path`` means a swap was interrupted: when ``path`` is missing
    (killed between the two renames) the old folder — the last good output — is put back;
    when ``path`` exists the swap had completed and the old folder is deleted.
    """
    path = Path(path)
    if not path.parent.is_dir():
        return
    for old in sorted(path.parent.glob(f".{glob.escape(path.name)}.old*")):
        m = _OLD_RE.match(old.name)
        if m is None or m["name"] != path.name:
            continue
        if not path.exists():
            os.replace(old, path)
        else:
            _remove(old)


def remove_stale(folder: str | Path, recursive: bool = True) -> list[Path]:
    """Delete the temporary files and folders of dead processes under ``folder`` and finish
    interrupted folder swaps (:func:`recover_dir`); returns what was removed or restored."""
    folder = Path(folder)
    done: list[Path] = []
    if not folder.is_dir():
        return done
    for top, dirs, files in os.walk(folder):
        here = Path(top)
        for name in sorted(dirs + files):
            m = _TMP_RE.match(name)
            if m is not None and (m["pid"] is None or not _pid_alive(int(m["pid"]))):
                _remove(here / name)
                done.append(here / name)
            o = _OLD_RE.match(name)
            if o is not None:
                recover_dir(here / o["name"])
                done.append(here / o["name"])
        dirs[:] = [d for d in dirs if not (_TMP_RE.match(d) or _OLD_RE.match(d))
                   and (here / d).exists()] if recursive else []
    return done


def _tmp_prefix(path: Path) -> str:
    return f".{path.name}.{os.getpid()}."


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary file path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path), suffix=path.suffix + ".tmp",
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o644 & ~_umask())
        _fault("write", path)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; swap it in for ``path`` on success.

    The swap is two renames (``path`` -> ``.NAME.old``, temporary -> ``path``) and a delete;
    a process killed at any point leaves either the old or the new folder in place, or the old
    one under ``.NAME.old``, which :func:`recover_dir` (run first here and by every step at
    start, via :meth:`Workspace.recover`) puts back.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recover_dir(path)
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_prefix(path), suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o755 & ~_umask())
        _fault("swap-begin", path)
        old = path.with_name(f".{path.name}.old")
        had_old = path.exists()
        if had_old:
            os.replace(path, old)
            _fault("swap-moved", path)
        os.replace(tmp, path)
        _fault("swap-placed", path)
        if had_old:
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


def read_json(path: str | Path, what: str = "file", kind: type = dict) -> Any:
    """Read JSON whose top level is a ``kind`` (object or list), turning a missing, broken or
    wrongly shaped file into one clear error."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"missing {what}", str(path), "run the step that writes it first")
    try:
        data = json.loads(path.read_bytes())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"unreadable {what} ({err})", str(path),
                         "rerun the step that writes it") from err
    if not isinstance(data, kind):
        names = {dict: "an object", list: "a list"}
        raise InputError(f"damaged {what}: the JSON holds {_json_kind(data)} where "
                         f"{names.get(kind, kind.__name__)} belongs", str(path),
                         "rerun the step that writes it")
    return data


def _json_kind(data: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(data), "a number")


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
    def coverage_dir(self) -> Path:
        return self.root / "coverage"

    @property
    def assignment(self) -> Path:
        return self.root / "assignment.json"

    @property
    def routes(self) -> Path:
        return self.root / "routes.json"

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
            man = json.loads(path.read_bytes())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return None  # a damaged manifest makes its step stale (it reruns)
        return man if isinstance(man, dict) else None

    def is_fresh(self, step: str, cfg: SkyplanConfig) -> bool:
        """True when the step's outputs exist and its inputs and config are unchanged."""
        man = self.read_manifest(step)
        if man is None or man.get("version") != __version__:
            return False
        sections = man.get("config_sections", [])
        known = set(type(cfg).model_fields)
        if not isinstance(sections, list) or not set(map(str, sections)) <= known:
            return False
        if man.get("config_digest") != cfg.digest(*sections):
            return False
        for group in ("inputs", "outputs"):
            files = man.get(group, {})
            if not isinstance(files, dict):
                return False
            for rel, digest in files.items():
                p = self.root / rel
                if not p.exists() or file_digest(p) != digest:
                    return False
        return True
