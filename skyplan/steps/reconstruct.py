"""`skyplan reconstruct`: structure from motion (COLMAP via pycolmap), geo-registered, dense.

Works on the captured photos (``WS/images``, planned poses from ``poses.json``) and on any
folder of JPEGs (``--images DIR``: intrinsics from EXIF focal length and focal-plane
resolution / 35 mm equivalent, positions from EXIF GPS). Steps: image checks -> SIFT sized to
the photos -> position priors -> matching (rule in :func:`choose_matching`; the plan's view
graph for our photos, :mod:`skyplan.recon.pairs`) -> guided rematching across the groups that
only weak pairs join (:func:`_rematch`) -> incremental (default) or global mapping
with the priors -> Sim3 geo-registration of every model and the merge of the geo-registered
ones (:mod:`skyplan.recon.sparse`) -> the prior check: misplaced photos out, photos outside
registered again with their planned pose as the gate (:mod:`skyplan.recon.priors`) -> dense
model (COLMAP patch-match on CUDA builds, else
CPU stereo, :mod:`skyplan.recon.dense`) -> ``WS/sfm/``: ``database.db``, ``model/``,
``points.ply`` (sparse), ``dense.ply``, ``mesh.ply``, ``report.json``. Written atomically;
a failed run leaves ``WS/sfm`` untouched and its database and COLMAP log in
``WS/sfm.failed/``.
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
from skyplan.formats.images import IMAGE_SUFFIXES, PoseRecord, read_exif, read_poses
from skyplan.geometry.viewgraph import LinkRule
from skyplan.logs import colmap_logging, tool_log_path
from skyplan.pipeline import record
from skyplan.recon import dense, load_pycolmap, pairs, priors, sparse
from skyplan.ui import info
from skyplan.workspace import Workspace, atomic_dir, file_digest, write_json

MIN_FEATURES = 100  # mean SIFT features per photo below which the cause is "no texture"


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


def choose_matching(cfg: SkyplanConfig, n_images: int, has_positions: bool,
                    has_plan: bool = False) -> str:
    """The matching rule: exhaustive for small sets (every pair, most robust), else the
    plan's view graph (pairs that see the same surface) when the planned poses and the fused
    mesh are there, else spatial when camera positions are known (GPS), else sequential in
    file (= flight) order."""
    m = cfg.reconstruct.matching
    if m != "auto":
        if m == "spatial" and not has_positions:
            raise InputError("spatial matching needs camera positions (poses.json or EXIF GPS)",
                             "reconstruct.matching", "use matching: auto or exhaustive")
        if m == "viewgraph" and not has_plan:
            raise InputError("viewgraph matching needs the planned poses (WS/images/poses.json)"
                             " and the fused mesh (WS/voxels/mesh.ply)", "reconstruct.matching",
                             "run capture and fuse, or use matching: auto")
        return m
    if n_images <= cfg.reconstruct.exhaustive_max_images:
        return "exhaustive"
    if has_plan:
        return "viewgraph"
    return "spatial" if has_positions else "sequential"


# --- the step ----------------------------------------------------------------------------------
def run(ws: Workspace, cfg: SkyplanConfig, images: Path | None = None) -> ReconstructResult:
    """Reconstruct ``images`` (default ``WS/images``) into ``WS/sfm``."""
    pycolmap = load_pycolmap()

    started = time.time()
    own = images is None
    folder = Path(ws.images_dir if own else images).resolve()
    entries = scan_images(folder)
    n = len(entries)
    positions, pos_source, origin = known_positions(ws, cfg, entries, own)
    plan_poses = _plan_poses(ws, entries) if own else []
    matching = choose_matching(cfg, n, bool(positions), bool(plan_poses))
    focal = _focal_policy(cfg, entries, plan_poses)
    opts = sparse.colmap_options(cfg, n, max(((e.width, e.height) for e in entries),
                                             key=lambda wh: wh[0] * wh[1]), focal["fixed"])
    opts["incremental"].use_prior_position = cfg.reconstruct.use_pose_priors and bool(positions)
    pycolmap.set_random_seed(int(cfg.seed))
    info(f"reconstruct: {n} images from {folder}; positions: {pos_source}; "
         f"{matching} matching, {cfg.reconstruct.mapper} mapping")
    if focal.pop("fixed"):
        info(f"  focal length fixed at the photos' own: the optical axes spread only "
             f"{focal['view_spread_deg']:.1f}° (< {cfg.reconstruct.fixed_focal_spread_deg:g}°)")
    timings: dict[str, float] = {}
    rc = cfg.reconstruct
    with atomic_dir(ws.sfm_dir) as tmp:
        try:
            with colmap_logging(ws):
                rec, report = _sparse(ws, cfg, folder, entries, positions, pos_source,
                                      plan_poses, matching, opts, tmp, timings)
            report["focal_length"] = focal
        except (InputError, RuntimeError, ValueError) as err:
            _keep_failed(ws, tmp)
            if isinstance(err, InputError):
                raise
            raise InputError(f"COLMAP failed ({err})", str(folder),
                             f"see {ws.sfm_failed_dir} (database.db, colmap.log)") from err
        model_dir = tmp / ws.sfm_model.name
        model_dir.mkdir()
        rec.write(model_dir)
        rec.export_PLY(tmp / ws.sfm_points.name)
        t = time.time()
        dense_info = _dense(ws, cfg, rec, folder, tmp)
        timings["dense_s"] = time.time() - t
        report.update({
            "enu_origin": origin, "dense": dense_info, "points_ply": ws.sfm_points.name,
            "colmap_version": str(getattr(pycolmap, "COLMAP_version", "")),
            "pycolmap_version": pycolmap.__version__,
            "timings_s": {k: round(v, 3) for k, v in timings.items()},
            "images_per_s": {k.replace("_s", ""): round(n / max(v, 1e-9), 3)
                             for k, v in timings.items()
                             if k in ("extraction_s", "matching_s", "mapping_s")}})
        write_json(tmp / ws.sfm_report.name, report)
    shutil.rmtree(ws.sfm_failed_dir, ignore_errors=True)
    extra: dict[str, Any] = {"images": str(folder)}
    if not own:  # a folder outside the workspace: recorded by digest, not as a WS input
        extra["images_digest"] = file_digest(folder)
    inputs = [ws.images_dir] if own else []
    if plan_poses:
        inputs.append(ws.voxel_mesh)
    outputs = [ws.sfm_model, ws.sfm_points, ws.sfm_report]
    outputs += [p for p in (ws.sfm_dense, ws.sfm_mesh) if p.exists()]
    record(ws, "reconstruct", cfg, started, extra=extra, inputs=inputs, outputs=outputs)
    geo = report["georegistration"]
    return ReconstructResult(captured=n, registered=report["registered_images"],
                             points=report["points3D"],
                             mean_reprojection_error_px=report["mean_reprojection_error_px"],
                             georegistered=geo["georegistered"], dense=dense_info["ok"],
                             matching=matching,
                             mapper=rc.mapper, report=report)


def _focal_policy(cfg: SkyplanConfig, entries: list[ImageEntry], plan_poses: list[PoseRecord]
                  ) -> dict[str, Any]:
    """Whether to keep the known (EXIF) focal length fixed: when the planned optical axes are
    nearly parallel (``reconstruct.fixed_focal_spread_deg``), bundle adjustment trades focal
    length for depth (a nadir block came out 1.4x too deep). For the options and the report."""
    rc = cfg.reconstruct
    spread = sparse.view_spread_deg([p.world_T_cam for p in plan_poses]) if plan_poses else None
    known = all(e.focal_px is not None for e in entries)
    fixed = bool(rc.refine_intrinsics and known and spread is not None
                 and spread < rc.fixed_focal_spread_deg)
    return {"fixed": fixed, "refined": bool(rc.refine_intrinsics and not fixed),
            "view_spread_deg": None if spread is None else round(spread, 2)}


def _plan_poses(ws: Workspace, entries: list[ImageEntry]) -> list[PoseRecord]:
    """Planned poses of the photos (name order) when every photo has one and the fused mesh
    exists: what view-graph pairing needs; else []."""
    if not (ws.poses.exists() and ws.voxel_mesh.exists()):
        return []
    by_name = {p.image: p for p in read_poses(ws.poses)}
    if any(e.name not in by_name for e in entries):
        return []
    return [by_name[e.name] for e in entries]


def _extract(cfg: SkyplanConfig, folder: Path, entries: list[ImageEntry],
             positions: dict[str, np.ndarray], opts: dict[str, Any], db_path: Path,
             timings: dict[str, float]) -> tuple[list[dict], list[int]]:
    """SIFT features per camera group into the database, and the pose priors: the cameras
    (size, focal and its source) and the keypoint count per image."""
    import pycolmap

    rc = cfg.reconstruct
    t = time.time()
    cameras = []
    for (w, h, f), names in camera_groups(entries):
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = rc.camera_model
        if f is not None:
            reader.camera_params = sparse.camera_params(rc.camera_model, w, h, f)
        pycolmap.extract_features(db_path, folder, image_names=names,
                                  camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=opts["extraction"],
                                  device=pycolmap.Device.cpu)
        cameras.append({"width": w, "height": h, "focal_px": f, "images": len(names),
                        "focal_source": "exif" if f is not None else
                        "guess (1.2 x max side; refined by bundle adjustment)"})
    timings["extraction_s"] = time.time() - t
    with pycolmap.Database.open(db_path) as db:
        n_kp = [db.num_keypoints_for_image(im.image_id) for im in db.read_all_images()]
        sparse.write_pose_priors(db, positions, rc.prior_position_std_m)
    info(f"  features: {np.mean(n_kp):.0f} per image (at most "
         f"{opts['extraction'].sift.max_num_features}; {timings['extraction_s']:.1f} s)")
    return cameras, n_kp


def _mapper(cfg: SkyplanConfig, db_path: Path, folder: Path, out: Path,
            opts: dict[str, Any]) -> list[Any]:
    """The configured mapper's models, largest first."""
    import pycolmap

    if cfg.reconstruct.mapper == "global":
        recs = pycolmap.global_mapping(db_path, folder, out, opts["global"])
    else:
        recs = pycolmap.incremental_mapping(db_path, folder, out, opts["incremental"])
    return sparse.order_models(recs)


def _map(cfg: SkyplanConfig, db_path: Path, folder: Path, out: Path, tmp: Path,
         positions: dict[str, np.ndarray], pos_source: str, opts: dict[str, Any],
         timings: dict[str, float]):
    """Mapping, geo-registration of every model and (``merge_models``) merging of the
    geo-registered ones: the models, their sizes, and the chosen model with its
    geo-registration, how many models it merges and how tracks join them."""
    rc = cfg.reconstruct
    t = time.time()
    models = _mapper(cfg, db_path, folder, out, opts)
    timings["mapping_s"] = time.time() - t
    t = time.time()
    geos = [sparse.georegister(r, positions, pos_source, opts["ransac"], cfg) for r in models]
    timings["georegistration_s"] = time.time() - t
    sizes = [r.num_reg_images() for r in models]
    info(f"  mapping: {len(models)} model(s) of {sizes} images ({timings['mapping_s']:.1f} s)")
    rec, geo, merged, links = (models[0], geos[0], 1, {}) if models else (None, {}, 0, {})
    parts = [r for r, g in zip(models, geos, strict=True) if g["georegistered"]]
    if rc.merge_models and len(parts) > 1 and geos[0]["georegistered"]:
        t = time.time()
        rec, owner = sparse.merge_models(parts, db_path, folder, tmp / "merge",
                                         opts["incremental"])
        shutil.rmtree(tmp / "merge", ignore_errors=True)
        geo = sparse.georegister(rec, positions, pos_source, opts["ransac"], cfg)
        merged = len(parts)
        links = sparse.track_connectivity(rec, owner, merged, rc.merge_min_shared_tracks)
        timings["merge_s"] = time.time() - t
        info(f"  merged {merged} geo-registered models: {rec.num_reg_images()} images, "
             f"{links['cross_group_tracks']} tracks across the former models, "
             f"{links['components']} component(s) at >= {links['min_shared_tracks']} shared "
             f"tracks ({timings['merge_s']:.1f} s)")
    return models, sizes, rec, geo, merged, links


def _sparse(ws: Workspace, cfg: SkyplanConfig, folder: Path, entries: list[ImageEntry],
            positions: dict[str, np.ndarray], pos_source: str, plan_poses: list[PoseRecord],
            matching: str, opts: dict[str, Any], tmp: Path, timings: dict[str, float]
            ) -> tuple[Any, dict[str, Any]]:
    """Extraction -> priors -> pairing + matching -> mapping -> geo-registration -> merge."""
    import pycolmap

    rc = cfg.reconstruct
    n = len(entries)
    db_path = tmp / ws.sfm_database.name
    cameras, n_kp = _extract(cfg, folder, entries, positions, opts, db_path, timings)
    t = time.time()
    pair_plan = None
    if matching == "viewgraph":
        pair_plan = _pair_plan(ws, cfg, plan_poses)
        st = pair_plan.stats
        info(f"  view graph: {st['pairs']} pairs ({st['bridge_pairs']} across "
             f"{st['candidate_groups']} view groups of sizes {st['candidate_group_sizes']})")
    timings["pairing_s"] = time.time() - t
    t = time.time()
    sparse.match(db_path, matching, opts, pair_plan.name_pairs() if pair_plan else None)
    timings["matching_s"] = time.time() - t
    rematched = (_rematch(ws, cfg, plan_poses, db_path, opts, timings)
                 if plan_poses and matching == "viewgraph" and rc.rematch_neighbors > 0 else {})
    min_inl = opts["verification"].min_num_inliers
    with pycolmap.Database.open(db_path) as db:
        groups, verified_pairs = sparse.view_groups(db, min_inl)
    info(f"  matching: {verified_pairs} verified image pairs, {len(groups)} view group(s) "
         f"({timings['matching_s']:.1f} s)")
    out = tmp / "mapper"
    out.mkdir()
    models, sizes, rec, geo, merged, links = _map(cfg, db_path, folder, out, tmp, positions,
                                                  pos_source, opts, timings)
    rec, geo, prior = _prior_check(ws, cfg, rec, geo, db_path, folder, tmp, positions,
                                   pos_source, plan_poses, opts, timings)
    registered = rec.num_reg_images() if rec is not None else 0
    _check_registered(cfg, registered, n, n_kp, verified_pairs, groups, sizes, folder)
    shutil.rmtree(out, ignore_errors=True)
    reg_names = sorted(rec.images[i].name for i in rec.reg_image_ids())
    report = {
        "images_dir": str(folder), "captured_images": n, "registered_images": registered,
        "registered_fraction": registered / n, "models": len(models), "model_sizes": sizes,
        "merged_models": merged, "merge_connectivity": links, "rematch": rematched,
        "prior_check": prior,
        "largest_model_fraction": (max(sizes) / n) if sizes else 0.0,
        "view_groups": [len(g) for g in groups],
        "unregistered": sorted({e.name for e in entries} - set(reg_names)),
        "points3D": int(rec.num_points3D()),
        "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
        "mean_track_length": float(rec.compute_mean_track_length()),
        "mean_observations_per_image": float(rec.compute_mean_observations_per_reg_image()),
        "mean_keypoints_per_image": float(np.mean(n_kp)) if n_kp else 0.0,
        "verified_image_pairs": verified_pairs, "matching": matching, "mapper": rc.mapper,
        "pairing": pair_plan.stats if pair_plan else {},
        "pose_priors": bool(opts["incremental"].use_prior_position),
        "cameras": cameras, "positions_source": pos_source,
        "georegistered": geo.get("georegistered", False), "georegistration": geo,
        **_consistent(geo, registered, n)}
    return rec, report


def _prior_check(ws: Workspace, cfg: SkyplanConfig, rec: Any, geo: dict[str, Any],
                 db_path: Path, folder: Path, tmp: Path, positions: dict[str, np.ndarray],
                 pos_source: str, plan_poses: list[PoseRecord], opts: dict[str, Any],
                 timings: dict[str, float]) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """The prior check (:mod:`skyplan.recon.priors`) on the geo-registered model: photos
    farther than the Sim3 inlier distance out; with the plan, each photo outside matched
    again with its co-visible photos in the model (``prior_rematch_neighbors``); every photo
    outside registered again with its planned pose as the gate; geo-registered again."""
    rc = cfg.reconstruct
    if not (rc.prior_check and rec is not None and geo.get("georegistered")):
        return rec, geo, {}
    t = time.time()
    tol = float(geo["ransac_max_error_m"])
    dropped = priors.drop_misplaced(rec, positions, tol)
    rematched: dict[str, Any] = {}
    if plan_poses and rc.prior_rematch_neighbors > 0:
        inside = {rec.images[i].name for i in rec.reg_image_ids()}
        out = np.array([p.image not in inside for p in plan_poses])
        if out.any():
            v, tri, r_max = _plan_surface(ws, cfg)
            cov = pairs.Covisibility(plan_poses, v, tri, rc.pair_samples, r_max,
                                     cfg.planning.incidence_max_deg, int(cfg.seed))
            idx = cov.partners(out, ~out, rc.prior_rematch_neighbors, rc.rematch_max_axis_deg)
            names = [p.image for p in plan_poses]
            rematched = sparse.rematch(db_path, [(names[i], names[j]) for i, j in idx], opts,
                                       rc.rematch_guided, rc.rematch_min_inliers)
    timings["prior_rematch_s"] = time.time() - t
    plan = {p.image: p.world_T_cam for p in plan_poses}
    rec, st = priors.check_and_reregister(rec, db_path, folder, tmp / "prior", positions, plan,
                                          opts["incremental"], tol, rc.prior_gate_deg,
                                          rc.prior_rounds, int(cfg.seed), dropped,
                                          rc.prior_min_inliers)
    shutil.rmtree(tmp / "prior", ignore_errors=True)
    geo = sparse.georegister(rec, positions, pos_source, opts["ransac"], cfg)
    timings["prior_check_s"] = time.time() - t
    info(f"  prior check: {st['dropped']} photo(s) placed more than {tol:g} m from their "
         f"position dropped; {st['registered']} of {st['candidates']} photos outside the "
         f"model registered with their planned pose ({timings['prior_check_s']:.1f} s)")
    return rec, geo, {**st, "rematch": rematched}


def _consistent(geo: dict[str, Any], registered: int, n: int) -> dict[str, Any]:
    """Registered photos whose geo-registered centre lies within the Sim3 inlier distance of
    its known position (a photo placed metres away is registered, but wrongly)."""
    if not geo.get("georegistered"):
        return {}
    ok = int(geo["inliers"])
    if ok < registered:
        info(f"  {registered - ok} of {registered} registered photos lie more than "
             f"{geo['ransac_max_error_m']:g} m from their known positions (wrongly placed)")
    return {"registered_consistent": ok, "registered_consistent_fraction": ok / n}


def _plan_surface(ws: Workspace, cfg: SkyplanConfig) -> tuple[np.ndarray, np.ndarray, float]:
    """Fused mesh (vertices, triangles) and the farthest useful viewing range."""
    import open3d as o3d

    m = o3d.io.read_triangle_mesh(str(ws.voxel_mesh))
    v, t = np.asarray(m.vertices, float), np.asarray(m.triangles, np.int64)
    if len(t) == 0:
        raise InputError("fused mesh has no triangles", str(ws.voxel_mesh), "rerun fuse")
    pl, cam = cfg.planning, cfg.camera
    # farthest useful range: twice the GSD limit's distance (baselines see from farther)
    r_max = 2.0 * pl.gsd_max_factor * pl.gsd_m * cam.focal_mm * 1e-3 / cam.pixel_pitch_m
    return v, t, r_max


def _pair_plan(ws: Workspace, cfg: SkyplanConfig, poses: list[PoseRecord]) -> pairs.PairPlan:
    v, t, r_max = _plan_surface(ws, cfg)
    rc, pl = cfg.reconstruct, cfg.planning
    return pairs.plan_pairs(poses, v, t, LinkRule.from_config(cfg), rc.pair_neighbors,
                            rc.pair_bridge_neighbors, rc.pair_samples, r_max,
                            pl.incidence_max_deg, int(cfg.seed))


def _rematch(ws: Workspace, cfg: SkyplanConfig, poses: list[PoseRecord], db_path: Path,
             opts: dict[str, Any], timings: dict[str, float]) -> dict[str, Any]:
    """Rounds of rematching across the strong-pair groups (components of the verified-pair
    graph at >= ``rematch_min_inliers``, where the incremental mapper splits): each photo with
    its ``rematch_neighbors`` most-overlapping co-visible photos of other groups, guided.
    Stops at one group, after ``rematch_rounds``, or when a round adds no strong pair."""
    import pycolmap

    rc = cfg.reconstruct
    t = time.time()
    names = [p.image for p in poses]
    where = {nm: k for k, nm in enumerate(names)}
    v, tri, r_max = _plan_surface(ws, cfg)
    cov = None                                   # formed once, at the first round that needs it
    rounds: list[dict[str, Any]] = []
    for _ in range(rc.rematch_rounds + 1):
        with pycolmap.Database.open(db_path) as db:
            groups, _ = sparse.view_groups(db, rc.rematch_min_inliers)
        sizes = [len(g) for g in groups]
        if len(groups) == 1 or len(rounds) == rc.rematch_rounds or (
                rounds and rounds[-1]["strong_pairs_after"] == rounds[-1]["strong_pairs_before"]):
            break
        label = np.zeros(len(names), np.int64)
        for k, g in enumerate(groups):
            label[[where[nm] for nm in g]] = k
        if cov is None:
            cov = pairs.Covisibility(poses, v, tri, rc.pair_samples, r_max,
                                     cfg.planning.incidence_max_deg, int(cfg.seed))
        idx = cov.cross_top_k(label, rc.rematch_neighbors, rc.rematch_max_axis_deg)
        st = sparse.rematch(db_path, [(names[i], names[j]) for i, j in idx], opts,
                            rc.rematch_guided, rc.rematch_min_inliers)
        rounds.append({"groups": sizes, **st})
        info(f"  rematch: strong-pair groups {sizes[:6]}{' ...' if len(sizes) > 6 else ''}: "
             f"{st['pairs']} pairs across them ({'guided' if rc.rematch_guided else 'new only'}"
             f"), inliers {st['inliers_before']} -> {st['inliers_after']}, pairs >= "
             f"{rc.rematch_min_inliers} {st['strong_pairs_before']} -> "
             f"{st['strong_pairs_after']}")
    timings["rematch_s"] = time.time() - t
    return {"min_inliers": rc.rematch_min_inliers, "rounds": rounds,
            "groups_before": rounds[0]["groups"] if rounds else sizes, "groups_after": sizes}


def _keep_failed(ws: Workspace, tmp: Path) -> None:
    """Database, pair list and COLMAP's log of a failed run -> ``WS/sfm.failed/``."""
    with atomic_dir(ws.sfm_failed_dir) as keep:
        for name in (ws.sfm_database.name, "pairs.txt", "rematch_pairs.txt"):
            if (tmp / name).exists():
                shutil.copy2(tmp / name, keep / name)
        log = tool_log_path(ws, "colmap")
        if log.exists():
            shutil.copy2(log, keep / "colmap.log")


def _check_registered(cfg: SkyplanConfig, registered: int, n: int, n_kp: list[int],
                      verified_pairs: int, groups: list[list[str]], model_sizes: list[int],
                      folder: Path) -> None:
    need = max(cfg.reconstruct.min_registered,
               int(np.ceil(cfg.reconstruct.min_registered_frac * n)))
    if registered >= need:
        return
    mean_kp = float(np.mean(n_kp)) if n_kp else 0.0
    big = [len(g) for g in groups if len(g) > 1]
    if mean_kp < MIN_FEATURES:
        cause = f"too little texture (only {mean_kp:.0f} features per image on average)"
        fix = "fly over more textured surfaces, or closer"
    elif not big or len(big) > 1 or big[0] < need:
        lone = sum(1 for g in groups if len(g) == 1)
        if not big:
            cause = f"no two photos match ({verified_pairs} verified pairs among {n} photos)"
        else:
            cause = (f"the photos form {len(big)} view group(s) of sizes {big[:8]}"
                     f"{' ...' if len(big) > 8 else ''} and {lone} unmatched photo(s); no "
                     "verified match links the groups")
        fix = ("fly with more overlap (planning.overlap_*) and bridge views between the "
               "groups (intermediate heights/pitches)")
    else:
        cause = (f"weak geometry: {verified_pairs} verified pairs join the views, but the "
                 f"mapper built {len(model_sizes)} model(s) of {model_sizes[:8]} images that "
                 "could not be geo-registered and merged")
        fix = "check the camera positions (poses.json / EXIF GPS) and the overlap"
    raise InputError(f"only {registered} of {n} images registered (need {need}); likely "
                     f"cause: {cause}", str(folder),
                     f"{fix}; database and COLMAP log kept in the workspace's sfm.failed/")


def _dense(ws: Workspace, cfg: SkyplanConfig, rec: Any, folder: Path, tmp: Path
           ) -> dict[str, Any]:
    """The dense model -> ``tmp/dense.ply`` + ``tmp/mesh.ply``; a failure keeps the sparse
    result and says so (one line)."""
    import pycolmap

    mode = cfg.reconstruct.dense
    if mode == "off":
        return {"ok": False, "method": "off", "note": "dense off (reconstruct.dense: off): "
                "the sparse model only"}
    if mode == "cuda" and not pycolmap.has_cuda:
        raise InputError("reconstruct.dense is cuda but this pycolmap has no CUDA",
                         "reconstruct.dense", "install pycolmap-cuda12 or use dense: auto/cpu")
    use_cuda = mode == "cuda" or (mode == "auto" and pycolmap.has_cuda)
    dense_ply, mesh_ply = tmp / ws.sfm_dense.name, tmp / ws.sfm_mesh.name
    try:
        if use_cuda:  # not exercised on CPU-only machines (CI has no CUDA)
            return _dense_cuda(pycolmap, rec, folder, tmp / "mvs", dense_ply, mesh_ply)
        return _dense_cpu(ws, cfg, rec, folder, tmp, dense_ply, mesh_ply)
    except Exception as err:  # noqa: BLE001 - any dense failure keeps the sparse result
        for p in (dense_ply, mesh_ply):
            p.unlink(missing_ok=True)
        shutil.rmtree(tmp / "mvs", ignore_errors=True)
        note = (f"dense {'cuda' if use_cuda else 'cpu'} failed "
                f"({err.__class__.__name__}: {err}); the sparse model is kept")
        info(f"  {note}")
        return {"ok": False, "method": "cuda" if use_cuda else "cpu", "note": note}


def _dense_cpu(ws: Workspace, cfg: SkyplanConfig, rec: Any, folder: Path, tmp: Path,
               dense_ply: Path, mesh_ply: Path) -> dict[str, Any]:
    import open3d as o3d
    import pycolmap

    with pycolmap.Database.open(tmp / ws.sfm_database.name) as db:
        links = sparse.verified_links(db, 30)
    res = dense.run_dense(rec, links, folder, cfg.reconstruct.stereo)
    if len(res.points) == 0:
        raise ValueError("no depth pixel survived the consistency checks")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(res.points))
    pcd.colors = o3d.utility.Vector3dVector(np.clip(res.colors, 0, 1))
    o3d.io.write_point_cloud(str(dense_ply), pcd, write_ascii=False)
    o3d.io.write_triangle_mesh(str(mesh_ply), res.mesh, write_ascii=False)
    st = res.stats
    info(f"  dense (cpu): {st['points']} points, mesh {st['mesh_triangles']} triangles from "
         f"{st['views_with_depth']}/{st['views']} depth maps "
         f"({sum(st['timings_s'].values()):.1f} s, peak {st['peak_rss_mib']:.0f} MiB)")
    return {**st, "ok": True, "method": "cpu", "note": st["method"],
            "dense_ply": dense_ply.name, "mesh_ply": mesh_ply.name}


def _dense_cuda(pycolmap: Any, rec: Any, images: Path, work: Path, dense_ply: Path,
                mesh_ply: Path) -> dict[str, Any]:
    """COLMAP patch-match stereo + fusion + Poisson meshing (CUDA builds of pycolmap)."""
    import resource

    t = time.time()
    model_dir = work / "sparse_in"
    model_dir.mkdir(parents=True)
    rec.write(model_dir)
    pycolmap.undistort_images(work, model_dir, images)
    t_und = time.time() - t
    t = time.time()
    pycolmap.patch_match_stereo(work)
    t_pm = time.time() - t
    t = time.time()
    fused = pycolmap.stereo_fusion(dense_ply, work, output_type="PLY")
    t_fu = time.time() - t
    t = time.time()
    pycolmap.poisson_meshing(dense_ply, mesh_ply)
    t_me = time.time() - t
    shutil.rmtree(work, ignore_errors=True)
    if not dense_ply.exists() or fused.num_points3D() == 0:
        raise RuntimeError("patch-match fusion produced no points")
    return {"ok": True, "method": "cuda", "note": "COLMAP patch-match stereo + stereo "
            "fusion + Poisson meshing", "points": int(fused.num_points3D()),
            "dense_ply": dense_ply.name, "mesh_ply": mesh_ply.name,
            "timings_s": {"undistort_s": round(t_und, 3), "stereo_s": round(t_pm, 3),
                          "fusion_s": round(t_fu, 3), "mesh_s": round(t_me, 3)},
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                                  1)}
