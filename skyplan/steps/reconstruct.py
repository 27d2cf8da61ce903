"""`skyplan reconstruct`: structure from motion with COLMAP (pycolmap), geo-registered.

Works on the captured photos (``WS/images``, camera positions from ``poses.json``) and on any
folder of JPEGs (``--images DIR``: intrinsics from EXIF focal length and focal-plane
resolution / 35 mm equivalent, positions from EXIF GPS). Steps: image checks -> SIFT
extraction (one COLMAP camera per distinct size and focal length) -> pose priors -> matching
(rule in :func:`choose_matching`) -> incremental (default) or global mapping -> Sim3
geo-registration of the largest model to the known camera positions (LO-RANSAC) -> dense
patch-match stereo + fusion only when pycolmap has CUDA, else the sparse points (said so) ->
``WS/sfm/``: ``database.db``, ``model/`` (binary COLMAP model), ``points.ply``,
``report.json``. Everything is written atomically; a failure leaves no partial output.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
from PIL import Image, UnidentifiedImageError

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.images import IMAGE_SUFFIXES, read_exif, read_poses
from skyplan.pipeline import record
from skyplan.ui import info
from skyplan.workspace import Workspace, atomic_dir, file_digest, write_json


@dataclass
class ImageEntry:
    name: str
    width: int
    height: int
    focal_px: float | None
    gps: tuple[float, float, float] | None


@dataclass
class ReconstructResult:
    captured: int
    registered: int
    points: int
    mean_reprojection_error_px: float
    georegistered: bool
    dense: bool
    matching: str
    mapper: str
    report: dict[str, Any] = field(default_factory=dict)


# --- input checks --------------------------------------------------------------------------------
def scan_images(folder: Path) -> list[ImageEntry]:
    """Readable images of a folder (sorted by name) with size, EXIF focal length and GPS."""
    if not folder.is_dir():
        raise InputError("image folder not found", str(folder),
                         "run `skyplan capture` or pass --images DIR")
    files = sorted(p for p in folder.iterdir()
                   if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError("no images (.jpg/.png/.tif) in the folder", str(folder),
                         "point --images at a folder of photos")
    out = []
    for p in files:
        try:
            with Image.open(p) as im:
                im.load()
                w, h = im.size
        except (UnidentifiedImageError, OSError, SyntaxError) as err:
            raise InputError(f"unreadable image ({err.__class__.__name__})", str(p),
                             "remove or replace the file") from err
        ex = read_exif(p, w, h)
        gps = None if ex.lat is None else (ex.lat, ex.lon, ex.alt)
        out.append(ImageEntry(name=p.name, width=w, height=h, focal_px=ex.focal_px, gps=gps))
    sizes = {(e.width, e.height) for e in out}
    if len(sizes) > 1 and any(e.focal_px is None for e in out):
        raise InputError(f"images of {len(sizes)} different sizes and some without camera "
                         "information (EXIF focal length)", str(folder),
                         "use photos of one camera, or photos with EXIF focal length")
    return out


def camera_groups(entries: list[ImageEntry]) -> list[tuple[tuple[int, int, float | None],
                                                           list[str]]]:
    """Images sharing one COLMAP camera: same size and focal length (0.1 px)."""
    groups: dict[tuple[int, int, float | None], list[str]] = {}
    for e in entries:
        key = (e.width, e.height, None if e.focal_px is None else round(e.focal_px, 1))
        groups.setdefault(key, []).append(e.name)
    return list(groups.items())


def known_positions(ws: Workspace, cfg: SkyplanConfig, entries: list[ImageEntry],
                    own_images: bool) -> tuple[dict[str, np.ndarray], str, dict[str, float]]:
    """Camera positions in the mission ENU frame: poses.json for our photos, else EXIF GPS.

    Returns (name -> position, source, ENU origin used)."""
    names = {e.name for e in entries}
    geo = cfg.geo
    origin = {"lat_deg": geo.lat_deg, "lon_deg": geo.lon_deg, "height_m": geo.height_m}
    if own_images and ws.poses.exists():
        pos = {p.image: p.centre.copy() for p in read_poses(ws.poses) if p.image in names}
        if pos:
            return pos, "poses.json", origin
    gps = [(e.name, e.gps) for e in entries if e.gps is not None]
    if not gps:
        return {}, "none", origin
    lat = np.array([g[1][0] for g in gps])
    lon = np.array([g[1][1] for g in gps])
    alt = np.array([g[1][2] for g in gps])
    e0, n0, _ = pymap3d.geodetic2enu(lat.mean(), lon.mean(), alt.mean(), geo.lat_deg,
                                     geo.lon_deg, geo.height_m)
    if np.hypot(e0, n0) > cfg.reconstruct.geo_max_offset_km * 1000.0:
        origin = {"lat_deg": float(lat.mean()), "lon_deg": float(lon.mean()),
                  "height_m": float(alt.mean())}
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, origin["lat_deg"], origin["lon_deg"],
                                   origin["height_m"])
    pos = {name: np.array([e[i], n[i], u[i]]) for i, (name, _) in enumerate(gps)}
    return pos, "exif-gps", origin


def choose_matching(cfg: SkyplanConfig, n_images: int, has_positions: bool) -> str:
    """The matching rule: exhaustive for small sets (every pair, most robust), else spatial
    when camera positions are known (GPS / plan), else sequential in file (= flight) order."""
    m = cfg.reconstruct.matching
    if m != "auto":
        if m == "spatial" and not has_positions:
            raise InputError("spatial matching needs camera positions (poses.json or EXIF GPS)",
                             "reconstruct.matching", "use matching: auto or exhaustive")
        return m
    if n_images <= cfg.reconstruct.exhaustive_max_images:
        return "exhaustive"
    return "spatial" if has_positions else "sequential"


# --- COLMAP options, built in one place ------------------------------------------------------
def colmap_options(cfg: SkyplanConfig, n_images: int) -> dict[str, Any]:
    """Every pycolmap option object this step uses, from ``cfg.reconstruct`` and ``cfg.seed``."""
    import pycolmap

    rc = cfg.reconstruct
    seed = int(cfg.seed)
    threads = int(rc.num_threads)
    ext = pycolmap.FeatureExtractionOptions()
    ext.num_threads = threads
    ext.use_gpu = False
    ext.max_image_size = rc.max_image_size
    ext.sift.max_num_features = rc.max_num_features
    match = pycolmap.FeatureMatchingOptions()
    match.num_threads = threads
    match.use_gpu = False
    verify = pycolmap.TwoViewGeometryOptions()
    verify.ransac.random_seed = seed
    verify.ransac.num_threads = 1
    exhaustive = pycolmap.ExhaustivePairingOptions()
    spatial = pycolmap.SpatialPairingOptions()
    spatial.ignore_z = False
    spatial.max_num_neighbors = min(rc.spatial_neighbors, max(1, n_images - 1))
    spatial.max_distance = 1e9  # neighbours by count: the plan already bounds spacing
    spatial.num_threads = threads
    sequential = pycolmap.SequentialPairingOptions()
    sequential.overlap = rc.sequential_overlap
    sequential.num_threads = threads
    inc = pycolmap.IncrementalPipelineOptions()
    inc.num_threads = threads
    inc.random_seed = seed
    inc.mapper.random_seed = seed
    inc.mapper.num_threads = threads
    inc.triangulation.random_seed = seed
    inc.min_model_size = min(inc.min_model_size, max(3, n_images // 4))
    inc.ba_refine_focal_length = rc.refine_intrinsics
    inc.ba_refine_extra_params = rc.refine_intrinsics
    glob = pycolmap.GlobalPipelineOptions()
    glob.num_threads = threads
    glob.random_seed = seed
    glob.mapper.num_threads = threads
    glob.mapper.random_seed = seed
    glob.mapper.rotation_averaging.random_seed = seed
    glob.mapper.global_positioning.random_seed = seed
    glob.mapper.global_positioning.use_gpu = False
    glob.mapper.bundle_adjustment.ceres.use_gpu = False
    glob.mapper.bundle_adjustment.refine_focal_length = rc.refine_intrinsics
    glob.mapper.bundle_adjustment.refine_extra_params = rc.refine_intrinsics
    ransac = pycolmap.RANSACOptions()
    ransac.random_seed = seed
    return {"extraction": ext, "matching": match, "verification": verify,
            "exhaustive": exhaustive, "spatial": spatial, "sequential": sequential,
            "incremental": inc, "global": glob, "ransac": ransac}


def camera_params(model: str, w: int, h: int, f: float) -> str:
    """COLMAP parameter string of ``model`` for focal ``f`` px, centred principal point."""
    cx, cy = w / 2.0, h / 2.0
    return {"SIMPLE_PINHOLE": f"{f},{cx},{cy}", "PINHOLE": f"{f},{f},{cx},{cy}",
            "SIMPLE_RADIAL": f"{f},{cx},{cy},0", "RADIAL": f"{f},{cx},{cy},0,0",
            "OPENCV": f"{f},{f},{cx},{cy},0,0,0,0"}[model]


# --- the step ----------------------------------------------------------------------------------
def run(ws: Workspace, cfg: SkyplanConfig, images: Path | None = None) -> ReconstructResult:
    """Reconstruct ``images`` (default ``WS/images``) into ``WS/sfm``."""
    import pycolmap

    started = time.time()
    own = images is None
    folder = Path(ws.images_dir if own else images).resolve()
    entries = scan_images(folder)
    n = len(entries)
    positions, pos_source, origin = known_positions(ws, cfg, entries, own)
    matching = choose_matching(cfg, n, bool(positions))
    opts = colmap_options(cfg, n)
    pycolmap.set_random_seed(int(cfg.seed))
    pycolmap.logging.minloglevel = 3  # COLMAP logs nothing below FATAL: we report ourselves
    info(f"reconstruct: {n} images from {folder}; positions: {pos_source}; "
         f"{matching} matching, {cfg.reconstruct.mapper} mapping")
    timings: dict[str, float] = {}
    rc = cfg.reconstruct
    with atomic_dir(ws.sfm_dir) as tmp:
        db_path = tmp / ws.sfm_database.name
        t = time.time()
        cameras = []
        for (w, h, f), names in camera_groups(entries):
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = rc.camera_model
            if f is not None:
                reader.camera_params = camera_params(rc.camera_model, w, h, f)
            pycolmap.extract_features(db_path, folder, image_names=names,
                                      camera_mode=pycolmap.CameraMode.SINGLE,
                                      reader_options=reader,
                                      extraction_options=opts["extraction"],
                                      device=pycolmap.Device.cpu)
            cameras.append({"width": w, "height": h, "focal_px": f, "images": len(names),
                            "focal_source": "exif" if f is not None else
                            "guess (1.2 x max side; refined by bundle adjustment)"})
        timings["extraction_s"] = time.time() - t
        with pycolmap.Database.open(db_path) as db:
            n_kp = [db.num_keypoints_for_image(im.image_id) for im in db.read_all_images()]
            _write_pose_priors(db, positions)
        info(f"  features: {np.mean(n_kp):.0f} per image ({timings['extraction_s']:.1f} s)")
        t = time.time()
        _match(pycolmap, db_path, matching, opts)
        timings["matching_s"] = time.time() - t
        with pycolmap.Database.open(db_path) as db:
            _, inliers = db.read_two_view_geometry_num_inliers()
            # pairs that passed geometric verification (COLMAP also stores failed ones)
            verified_pairs = int(np.sum(np.asarray(inliers) >=
                                        opts["verification"].min_num_inliers))
        info(f"  matching: {verified_pairs} verified image pairs ({timings['matching_s']:.1f} s)")
        t = time.time()
        out = tmp / "mapper"
        out.mkdir()
        if rc.mapper == "global":
            recs = pycolmap.global_mapping(db_path, folder, out, opts["global"])
        else:
            recs = pycolmap.incremental_mapping(db_path, folder, out, opts["incremental"])
        timings["mapping_s"] = time.time() - t
        rec = max(recs.values(), key=lambda r: r.num_reg_images()) if recs else None
        registered = rec.num_reg_images() if rec is not None else 0
        _check_registered(cfg, registered, n, n_kp, verified_pairs, folder)
        t = time.time()
        geo = _georegister(pycolmap, rec, positions, pos_source, opts["ransac"], cfg)
        timings["georegistration_s"] = time.time() - t
        model_dir = tmp / ws.sfm_model.name
        model_dir.mkdir()
        rec.write(model_dir)
        points_path = tmp / ws.sfm_points.name
        dense, dense_note = False, ""
        t = time.time()
        if rc.dense == "off":
            dense_note = "dense MVS off (reconstruct.dense: off): points.ply is the sparse model"
        elif not pycolmap.has_cuda:
            dense_note = ("pycolmap has no CUDA: dense MVS (patch-match) skipped, points.ply "
                          "is the sparse SfM model")
        else:
            try:
                dense = _dense(pycolmap, model_dir, folder, tmp / "dense", points_path)
                dense_note = "dense patch-match stereo + fusion" if dense else \
                    "dense fusion produced no points: points.ply is the sparse model"
            except Exception as err:  # a CUDA/runtime failure: keep the sparse result
                dense_note = f"dense MVS failed ({err}): points.ply is the sparse model"
        if not dense:
            rec.export_PLY(points_path)
        timings["dense_s"] = time.time() - t
        shutil.rmtree(out, ignore_errors=True)
        reg_names = sorted(rec.images[i].name for i in rec.reg_image_ids())
        report = {
            "images_dir": str(folder), "captured_images": n, "registered_images": registered,
            "registered_fraction": registered / n, "models": len(recs),
            "unregistered": sorted({e.name for e in entries} - set(reg_names)),
            "points3D": int(rec.num_points3D()),
            "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
            "mean_track_length": float(rec.compute_mean_track_length()),
            "mean_observations_per_image": float(rec.compute_mean_observations_per_reg_image()),
            "mean_keypoints_per_image": float(np.mean(n_kp)) if n_kp else 0.0,
            "verified_image_pairs": verified_pairs, "matching": matching, "mapper": rc.mapper,
            "cameras": cameras, "positions_source": pos_source, "enu_origin": origin,
            "georegistered": geo["georegistered"], "georegistration": geo,
            "dense": dense, "dense_note": dense_note, "points_ply": ws.sfm_points.name,
            "colmap_version": str(getattr(pycolmap, "COLMAP_version", "")),
            "pycolmap_version": pycolmap.__version__,
            "timings_s": {k: round(v, 3) for k, v in timings.items()},
            "images_per_s": {k.replace("_s", ""): round(n / max(v, 1e-9), 3)
                             for k, v in timings.items()
                             if k in ("extraction_s", "matching_s", "mapping_s")},
        }
        write_json(tmp / ws.sfm_report.name, report)
    extra: dict[str, Any] = {"images": str(folder)}
    if not own:  # a folder outside the workspace: recorded by digest, not as a WS input
        extra["images_digest"] = file_digest(folder)
    record(ws, "reconstruct", cfg, started, extra=extra,
           inputs=None if own else [])
    return ReconstructResult(captured=n, registered=registered, points=report["points3D"],
                             mean_reprojection_error_px=report["mean_reprojection_error_px"],
                             georegistered=geo["georegistered"], dense=dense, matching=matching,
                             mapper=rc.mapper, report=report)


def _write_pose_priors(db: Any, positions: dict[str, np.ndarray]) -> None:
    """Replace any EXIF-derived priors by ours, in the mission ENU frame (CARTESIAN)."""
    import pycolmap

    db.clear_pose_priors()
    for im in db.read_all_images():
        p = positions.get(im.name)
        if p is None:
            continue
        prior = pycolmap.PosePrior()
        prior.corr_data_id = im.data_id
        prior.position = np.asarray(p, dtype=float)
        prior.position_covariance = np.eye(3)
        prior.coordinate_system = pycolmap.PosePriorCoordinateSystem.CARTESIAN
        db.write_pose_prior(prior)


def _match(pycolmap: Any, db_path: Path, matching: str, opts: dict[str, Any]) -> None:
    kw = {"matching_options": opts["matching"], "verification_options": opts["verification"],
          "device": pycolmap.Device.cpu}
    if matching == "exhaustive":
        pycolmap.match_exhaustive(db_path, pairing_options=opts["exhaustive"], **kw)
    elif matching == "spatial":
        pycolmap.match_spatial(db_path, pairing_options=opts["spatial"], **kw)
    else:
        pycolmap.match_sequential(db_path, pairing_options=opts["sequential"], **kw)


def _check_registered(cfg: SkyplanConfig, registered: int, n: int, n_kp: list[int],
                      verified_pairs: int, folder: Path) -> None:
    need = max(cfg.reconstruct.min_registered,
               int(np.ceil(cfg.reconstruct.min_registered_frac * n)))
    if registered >= need:
        return
    mean_kp = float(np.mean(n_kp)) if n_kp else 0.0
    if mean_kp < 300:
        cause = f"too little texture (only {mean_kp:.0f} features per image on average)"
    elif verified_pairs < n:
        cause = (f"too little overlap between photos (only {verified_pairs} matching image "
                 f"pairs for {n} images)")
    else:
        cause = (f"weak geometry ({verified_pairs} matching pairs, but the views do not "
                 "connect into one model: overlap or baseline too small)")
    raise InputError(f"only {registered} of {n} images registered (need {need}); likely "
                     f"cause: {cause}", str(folder),
                     "fly with more overlap (planning.overlap_*), closer, or over more "
                     "textured surfaces")


def _georegister(pycolmap: Any, rec: Any, positions: dict[str, np.ndarray], source: str,
                 ransac: Any, cfg: SkyplanConfig) -> dict[str, Any]:
    """Sim3 from reconstructed camera centres to the known positions, applied to ``rec``."""
    reg = [rec.images[i] for i in rec.reg_image_ids()]
    common = [im for im in reg if im.name in positions]
    if len(common) < 3:
        return {"georegistered": False, "source": source, "common_images": len(common),
                "note": "fewer than 3 registered images with known positions: model left in "
                        "its arbitrary SfM frame"}
    names = [im.name for im in common]
    tgt = np.stack([positions[nm] for nm in names])
    src = np.stack([im.projection_center() for im in common])
    spread = float(np.sqrt(((tgt - tgt.mean(0)) ** 2).sum(1).mean()))
    base = cfg.reconstruct.georegister_max_error_m
    ransac.max_error = base if source == "poses.json" else max(base, 0.05 * spread, 5.0)
    est = pycolmap.estimate_sim3d_robust(src, tgt, ransac)
    if not est or est.get("tgt_from_src") is None:
        return {"georegistered": False, "source": source, "common_images": len(common),
                "note": "Sim3 RANSAC found no consistent transform"}
    sim = est["tgt_from_src"]
    T = np.asarray(sim.matrix(), dtype=float)
    err = np.linalg.norm(src @ T[:, :3].T + T[:, 3] - tgt, axis=1)
    inl = err <= ransac.max_error
    if inl.sum() < 3:
        return {"georegistered": False, "source": source, "common_images": len(common),
                "note": "Sim3 RANSAC: fewer than 3 inliers"}
    rec.transform(sim)
    centres = np.stack([rec.images[im.image_id].projection_center() for im in common])
    err = np.linalg.norm(centres - tgt, axis=1)
    return {"georegistered": True, "source": source, "common_images": len(common),
            "inliers": int(inl.sum()), "scale": float(np.asarray(sim.scale).reshape(-1)[0]),
            "matrix_3x4": [[round(float(v), 9) for v in row] for row in T],
            "ransac_max_error_m": float(ransac.max_error),
            "centre_error_mean_m": float(err.mean()),
            "centre_error_median_m": float(np.median(err)),
            "centre_error_max_m": float(err.max()),
            "camera_spread_m": spread}


def _dense(pycolmap: Any, model_dir: Path, images: Path, work: Path, points_path: Path) -> bool:
    """Patch-match stereo + fusion (CUDA builds only); writes ``points_path``."""
    pycolmap.undistort_images(work, model_dir, images)
    pycolmap.patch_match_stereo(work)
    fused = pycolmap.stereo_fusion(points_path, work, output_type="PLY")
    info(f"dense fusion: {fused.num_points3D()} points")
    ok = points_path.exists() and fused.num_points3D() > 0
    shutil.rmtree(work, ignore_errors=True)
    return ok
