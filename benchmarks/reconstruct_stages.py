"""Sparse-stage variants on a workspace that has already been reconstructed (issue 11).

Runs one stage of `skyplan reconstruct` again with changed ``reconstruct`` settings on the
same inputs, so before and after see the same photos (and, for mapping, the same database):

- ``map WS``: incremental mapping on a copy of ``WS/sfm/database.db`` (same features and
  matches), then the Sim3 geo-registration of the largest model: models, registered photos,
  camera-centre error against the plan, points, reprojection error;
- ``prior WS --db DB --model DIR``: the prior check of :mod:`skyplan.recon.priors` alone on
  a mapper's model and its database (copied): registered and consistently placed photos
  before and after, seconds;
- ``extract WS --images K``: SIFT extraction of K photos (evenly spaced in name order) into a
  fresh database: seconds and features per photo.

Both report wall, process CPU (user + sys, COLMAP's threads included) and the 1-minute load
average before and after, and add the run under ``--label`` to
``benchmarks/results/reconstruct_stages.json``. Usage::

    python benchmarks/reconstruct_stages.py map WS --label before \\
        --set ba_global_ignore_redundant_points=false
    python benchmarks/reconstruct_stages.py extract WS --images 40 --label oct0 \\
        --set sift_first_octave=0
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skyplan.config import load_config, with_overrides  # noqa: E402
from skyplan.recon import sparse  # noqa: E402
from skyplan.steps import reconstruct  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "reconstruct_stages.json"


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _setup(ws_path: Path, sets: list[str]):
    ws = Workspace(ws_path)
    values = {f"reconstruct.{k}": yaml.safe_load(v) for k, v in (s.split("=", 1) for s in sets)}
    cfg = with_overrides(load_config(ws.root / "skyplan.yaml"), values, "--set")
    entries = reconstruct.scan_images(ws.images_dir)
    return ws, cfg, entries


def _options(cfg, entries, plan_poses) -> dict:
    focal = reconstruct._focal_policy(cfg, entries, plan_poses)
    size = max(((e.width, e.height) for e in entries), key=lambda wh: wh[0] * wh[1])
    return sparse.colmap_options(cfg, len(entries), size, focal["fixed"])


def run_map(ws_path: Path, sets: list[str], db_path: Path | None = None) -> dict:
    """Mapping on a copy of the workspace's database (or ``db_path``, e.g. a failed run's
    ``sfm.failed/database.db``) with the changed settings."""
    import pycolmap

    ws, cfg, entries = _setup(ws_path, sets)
    plan = reconstruct._plan_poses(ws, entries)
    positions, source, _ = reconstruct.known_positions(ws, cfg, entries, True)
    opts = _options(cfg, entries, plan)
    opts["incremental"].use_prior_position = cfg.reconstruct.use_pose_priors and bool(positions)
    pycolmap.set_random_seed(int(cfg.seed))
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-bench-map-"))
    try:
        db = tmp / "database.db"
        shutil.copy(db_path or ws.sfm_database, db)
        out = tmp / "mapper"
        out.mkdir()
        c0, t0 = _cpu(), time.time()
        recs = pycolmap.incremental_mapping(db, ws.images_dir, out, opts["incremental"])
        wall, cpu = time.time() - t0, _cpu() - c0
        models = sparse.order_models(recs)
        sizes = [r.num_reg_images() for r in models]
        rec = models[0]
        geo = sparse.georegister(rec, positions, source, opts["ransac"], cfg)
        res = {"photos": len(entries), "models": len(models), "model_sizes": sizes,
               "registered_largest": sizes[0],
               "largest_fraction": round(sizes[0] / len(entries), 4),
               **_model_stats(rec, geo, len(entries)),
               "mapping_wall_s": round(wall, 1), "mapping_cpu_s": round(cpu, 1)}
        if cfg.reconstruct.prior_check:
            res["prior_check"] = _prior(ws, cfg, rec, geo, db, positions, source, opts, plan,
                                        tmp, len(entries))
        return res
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _model_stats(rec, geo: dict, n: int) -> dict:
    """Registered / consistent photos, points, reprojection, centre errors of a model."""
    return {"registered": rec.num_reg_images(),
            "registered_fraction": round(rec.num_reg_images() / n, 4),
            "registered_consistent": int(geo.get("inliers", 0)),
            "registered_consistent_fraction": round(int(geo.get("inliers", 0)) / n, 4),
            "points3D": int(rec.num_points3D()),
            "mean_reprojection_error_px": round(rec.compute_mean_reprojection_error(), 4),
            "centre_error_median_m": round(geo.get("centre_error_median_m", np.nan), 4),
            "centre_error_max_m": round(geo.get("centre_error_max_m", np.nan), 4)}


def _prior(ws, cfg, rec, geo, db: Path, positions, source, opts, plan, tmp: Path,
           n: int) -> dict:
    """The step's prior check on a geo-registered model: its stats, the model after, time."""
    c0, t0 = _cpu(), time.time()
    timings: dict = {}
    rec, geo, st = reconstruct._prior_check(ws, cfg, rec, geo, db, ws.images_dir, tmp,
                                            positions, source, plan, opts, timings)
    wall, cpu = time.time() - t0, _cpu() - c0
    return {**st, "after": _model_stats(rec, geo, n), "wall_s": round(wall, 1),
            "cpu_s": round(cpu, 1), "timings_s": {k: round(v, 1) for k, v in timings.items()}}


def run_prior(ws_path: Path, sets: list[str], db_path: Path, model: Path) -> dict:
    """The prior check alone on a model a mapper wrote (``model``) with its database
    (``db_path``, copied first): before and after."""
    import pycolmap

    ws, cfg, entries = _setup(ws_path, sets)
    plan = reconstruct._plan_poses(ws, entries)
    positions, source, _ = reconstruct.known_positions(ws, cfg, entries, True)
    opts = _options(cfg, entries, plan)
    pycolmap.set_random_seed(int(cfg.seed))
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-bench-prior-"))
    try:
        db = tmp / "database.db"
        shutil.copy(db_path, db)
        rec = pycolmap.Reconstruction(model)
        geo = sparse.georegister(rec, positions, source, opts["ransac"], cfg)
        before = _model_stats(rec, geo, len(entries))
        return {"photos": len(entries), "before": before,
                "prior_check": _prior(ws, cfg, rec, geo, db, positions, source, opts, plan,
                                      tmp, len(entries))}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_extract(ws_path: Path, sets: list[str], k: int) -> dict:
    """SIFT extraction of ``k`` evenly spaced photos into a fresh database."""
    import pycolmap

    ws, cfg, entries = _setup(ws_path, sets)
    idx = np.unique(np.linspace(0, len(entries) - 1, min(k, len(entries))).round().astype(int))
    subset = [entries[i] for i in idx]
    opts = _options(cfg, entries, [])
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-bench-ext-"))
    try:
        db = tmp / "database.db"
        c0, t0 = _cpu(), time.time()
        (w, h, f), _ = reconstruct.camera_groups(subset)[0]
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = cfg.reconstruct.camera_model
        if f is not None:
            reader.camera_params = sparse.camera_params(cfg.reconstruct.camera_model, w, h, f)
        pycolmap.extract_features(db, ws.images_dir, image_names=[e.name for e in subset],
                                  camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                  extraction_options=opts["extraction"],
                                  device=pycolmap.Device.cpu)
        wall, cpu = time.time() - t0, _cpu() - c0
        with pycolmap.Database.open(db) as d:
            kp = [d.num_keypoints_for_image(im.image_id) for im in d.read_all_images()]
        ext = opts["extraction"]
        return {"photos": len(subset), "size": [w, h], "first_octave": ext.sift.first_octave,
                "max_num_features": ext.sift.max_num_features,
                "features_mean": round(float(np.mean(kp)), 1), "features_min": int(min(kp)),
                "extraction_wall_s": round(wall, 1), "extraction_cpu_s": round(cpu, 1),
                "cpu_s_per_photo": round(cpu / len(subset), 3)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("stage", choices=["map", "extract", "prior"])
    ap.add_argument("workspace", type=Path)
    ap.add_argument("--label", required=True)
    ap.add_argument("--set", dest="sets", action="append", default=[],
                    help="reconstruct.KEY=VALUE (YAML value), repeatable")
    ap.add_argument("--images", type=int, default=40)
    ap.add_argument("--db", type=Path, default=None, help="map, prior: database to copy")
    ap.add_argument("--model", type=Path, default=None, help="prior: the mapper's model")
    args = ap.parse_args()
    if args.stage == "prior" and (args.db is None or args.model is None):
        ap.error("prior needs --db and --model")
    load0 = os.getloadavg()[0]
    if args.stage == "map":
        res = run_map(args.workspace, args.sets, args.db)
    elif args.stage == "prior":
        res = run_prior(args.workspace, args.sets, args.db, args.model)
    else:
        res = run_extract(args.workspace, args.sets, args.images)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    res.update({"stage": args.stage, "workspace": str(args.workspace), "set": args.sets,
                "commit": commit, "machine": f"{platform.machine()}, {os.cpu_count()} cores "
                                             "(shared)",
                "load_before": round(load0, 2), "load_after": round(os.getloadavg()[0], 2),
                "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                                      / 1024, 1)})
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    data[args.label] = res
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
