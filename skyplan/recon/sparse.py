"""The COLMAP sparse stage (pycolmap): options, pose priors, matching, view groups,
geo-registration and the merge of sub-models that share the pose-prior frame.

Merging: the incremental mapper may return several models when some photo groups link only
through a few weak pairs (the low, upward-looking eave ring and the high, downward views).
Every model is geo-registered on its own (Sim3 of its camera centres to the known positions),
so all of them live in the mission frame; :func:`merge_models` puts their cameras into one
reconstruction (the larger model's pose wins for a photo in two), triangulates all verified
matches with those poses fixed (tracks now cross the former model borders), then continues
the incremental mapper from that model with the position priors (it registers the photos no
model took and bundle-adjusts everything jointly). Merged models are counted in the report,
with the tracks that join them (:func:`track_connectivity`). :func:`rematch` matches chosen
pairs again with guided matching (before mapping, across the groups weak pairs join).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from skyplan.config import SkyplanConfig


def feature_count(cfg: SkyplanConfig, width: int, height: int) -> int:
    """SIFT features per photo: ``max_num_features``, or when 0 one per ``features_px``
    pixels of the photo at the sparse scale (``max_image_size``), clamped to 1024..4096."""
    rc = cfg.reconstruct
    if rc.max_num_features:
        return int(rc.max_num_features)
    s = 1.0 if rc.max_image_size <= 0 else min(1.0, rc.max_image_size / max(width, height))
    return int(np.clip(round(width * height * s * s / rc.features_px), 1024, 4096))


def first_octave(cfg: SkyplanConfig, width: int, height: int) -> int:
    """SIFT's first octave: ``sift_first_octave``, or when ``auto`` -1 (the photo doubled
    first) while the photo's longer side at the sparse scale is at most
    ``sift_upsample_max_px``, else 0 (the doubled pyramid costs ~4x and a large photo's own
    pixels already give :func:`feature_count` features)."""
    rc = cfg.reconstruct
    if rc.sift_first_octave != "auto":
        return int(rc.sift_first_octave)
    side = max(width, height)
    if rc.max_image_size > 0:
        side = min(side, rc.max_image_size)
    return -1 if side <= rc.sift_upsample_max_px else 0


def colmap_options(cfg: SkyplanConfig, n_images: int, size: tuple[int, int] = (1600, 1067),
                   fixed_focal: bool = False) -> dict[str, Any]:
    """Every pycolmap option object of the step, from ``cfg.reconstruct`` and ``cfg.seed``
    (``size``: the largest photo, for the feature count; ``fixed_focal``: keep the focal
    length out of both mappers' bundle adjustments)."""
    import pycolmap

    rc = cfg.reconstruct
    seed = int(cfg.seed)
    threads = int(rc.num_threads)
    ext = pycolmap.FeatureExtractionOptions()
    ext.num_threads = threads
    ext.use_gpu = False
    ext.max_image_size = rc.max_image_size
    ext.sift.max_num_features = feature_count(cfg, *size)
    ext.sift.first_octave = first_octave(cfg, *size)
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
    imported = pycolmap.ImportedPairingOptions()
    inc = pycolmap.IncrementalPipelineOptions()
    inc.num_threads = threads
    inc.random_seed = seed
    inc.mapper.random_seed = seed
    inc.mapper.num_threads = threads
    inc.triangulation.random_seed = seed
    inc.mapper.abs_pose_min_num_inliers = rc.abs_pose_min_num_inliers
    inc.mapper.abs_pose_min_inlier_ratio = rc.abs_pose_min_inlier_ratio
    inc.mapper.ba_global_ignore_redundant_points3D = rc.ba_global_ignore_redundant_points
    inc.min_model_size = min(inc.min_model_size, max(3, n_images // 20))
    inc.ba_refine_focal_length = rc.refine_intrinsics and not fixed_focal
    inc.ba_refine_extra_params = rc.refine_intrinsics
    inc.use_prior_position = rc.use_pose_priors
    inc.use_robust_loss_on_prior_position = True
    glob = pycolmap.GlobalPipelineOptions()
    glob.num_threads = threads
    glob.random_seed = seed
    glob.mapper.num_threads = threads
    glob.mapper.random_seed = seed
    glob.mapper.rotation_averaging.random_seed = seed
    glob.mapper.global_positioning.random_seed = seed
    glob.mapper.global_positioning.use_gpu = False
    glob.mapper.bundle_adjustment.ceres.use_gpu = False
    glob.mapper.bundle_adjustment.refine_focal_length = rc.refine_intrinsics and not fixed_focal
    glob.mapper.bundle_adjustment.refine_extra_params = rc.refine_intrinsics
    ransac = pycolmap.RANSACOptions()
    ransac.random_seed = seed
    return {"extraction": ext, "matching": match, "verification": verify,
            "exhaustive": exhaustive, "spatial": spatial, "sequential": sequential,
            "imported": imported, "incremental": inc, "global": glob, "ransac": ransac}


def view_spread_deg(world_T_cam: np.ndarray) -> float:
    """Largest angle (degrees) between a photo's optical axis (camera +z) and their mean: near
    0 for a nadir block, where bundle adjustment cannot tell focal length from depth."""
    axes = np.asarray(world_T_cam, float)[:, :3, 2]
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    mean = axes.sum(axis=0)
    norm = np.linalg.norm(mean)
    if norm < 1e-9:
        return 180.0
    cos = np.clip(axes @ (mean / norm), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


def camera_params(model: str, w: int, h: int, f: float) -> str:
    """COLMAP parameter string of ``model`` for focal ``f`` px, centred principal point."""
    cx, cy = w / 2.0, h / 2.0
    return {"SIMPLE_PINHOLE": f"{f},{cx},{cy}", "PINHOLE": f"{f},{f},{cx},{cy}",
            "SIMPLE_RADIAL": f"{f},{cx},{cy},0", "RADIAL": f"{f},{cx},{cy},0,0",
            "OPENCV": f"{f},{f},{cx},{cy},0,0,0,0"}[model]


def write_pose_priors(db: Any, positions: dict[str, np.ndarray], std_m: float) -> None:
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
        prior.position_covariance = np.eye(3) * std_m ** 2
        prior.coordinate_system = pycolmap.PosePriorCoordinateSystem.CARTESIAN
        db.write_pose_prior(prior)


def match(db_path: Path, matching: str, opts: dict[str, Any],
          pairs: list[tuple[str, str]] | None = None, pair_file: str = "pairs.txt") -> None:
    """Match and verify: exhaustive / spatial / sequential, or the given name ``pairs``
    (written to ``pair_file`` beside the database)."""
    import pycolmap

    kw = {"matching_options": opts["matching"], "verification_options": opts["verification"],
          "device": pycolmap.Device.cpu}
    if matching == "exhaustive":
        pycolmap.match_exhaustive(db_path, pairing_options=opts["exhaustive"], **kw)
    elif matching == "spatial":
        pycolmap.match_spatial(db_path, pairing_options=opts["spatial"], **kw)
    elif matching == "sequential":
        pycolmap.match_sequential(db_path, pairing_options=opts["sequential"], **kw)
    else:
        path = db_path.with_name(pair_file)
        path.write_text("".join(f"{a} {b}\n" for a, b in pairs or []))
        opts["imported"].match_list_path = path
        pycolmap.match_image_pairs(db_path, pairing_options=opts["imported"], **kw)


def view_groups(db: Any, min_inliers: int) -> tuple[list[list[str]], int]:
    """Photos linked by verified pairs (≥ ``min_inliers``): groups (largest first), pairs."""
    import pycolmap

    images = sorted(db.read_all_images(), key=lambda im: im.image_id)
    index = {im.image_id: k for k, im in enumerate(images)}
    pair_ids, inliers = db.read_two_view_geometry_num_inliers()
    ok = np.asarray(inliers) >= min_inliers
    ab = [pycolmap.pair_id_to_image_pair(int(p)) for p, good in zip(pair_ids, ok, strict=True)
          if good]
    n = len(images)
    if ab:
        i = np.array([index[a] for a, _ in ab])
        j = np.array([index[b] for _, b in ab])
    else:
        i = j = np.zeros(0, np.int64)
    g = csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    _, label = connected_components(g, directed=False)
    groups: dict[int, list[str]] = {}
    for k, im in enumerate(images):
        groups.setdefault(int(label[k]), []).append(im.name)
    return sorted(groups.values(), key=lambda g: (-len(g), g[0])), int(ok.sum())


def verified_links(db: Any, min_inliers: int) -> dict[tuple[int, int], int]:
    """(image_id_a, image_id_b) -> inlier count of the verified pairs (≥ ``min_inliers``)."""
    import pycolmap

    pair_ids, inliers = db.read_two_view_geometry_num_inliers()
    return {pycolmap.pair_id_to_image_pair(int(p)): int(n)
            for p, n in zip(pair_ids, inliers, strict=True) if n >= min_inliers}


def georegister(rec: Any, positions: dict[str, np.ndarray], source: str, ransac: Any,
                cfg: SkyplanConfig) -> dict[str, Any]:
    """Sim3 from reconstructed camera centres to the known positions, applied to ``rec``."""
    import pycolmap

    reg = [rec.images[i] for i in sorted(rec.reg_image_ids())]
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
    return {"georegistered": True, "source": source, "common_images": len(common),
            "inliers": int(inl.sum()), "scale": float(np.asarray(sim.scale).reshape(-1)[0]),
            "matrix_3x4": [[round(float(v), 9) for v in row] for row in T],
            "ransac_max_error_m": float(ransac.max_error), "camera_spread_m": spread,
            **centre_errors(rec, positions)}


def centre_errors(rec: Any, positions: dict[str, np.ndarray]) -> dict[str, float]:
    """Distances of the registered camera centres to the known positions."""
    ims = [rec.images[i] for i in sorted(rec.reg_image_ids()) if rec.images[i].name in positions]
    if not ims:
        return {}
    err = np.linalg.norm(np.stack([im.projection_center() for im in ims])
                         - np.stack([positions[im.name] for im in ims]), axis=1)
    return {"centre_error_mean_m": float(err.mean()),
            "centre_error_median_m": float(np.median(err)),
            "centre_error_max_m": float(err.max())}


def order_models(recs: dict[int, Any]) -> list[Any]:
    """Models largest first (ties: smallest image id), a canonical order."""
    return sorted(recs.values(), key=lambda r: (-r.num_reg_images(),
                                                min(r.reg_image_ids(), default=0)))


def merge_models(parts: list[Any], db_path: Path, image_dir: Path, work: Path,
                 inc: Any) -> tuple[Any, dict[int, int]]:
    """One reconstruction from geo-registered ``parts`` (largest first): union of poses,
    triangulation of every verified match with the poses fixed, then the incremental mapper
    continued from it (registers the rest, joint bundle adjustment with the priors).
    Returns it and, per image id, the index of the part whose pose seeded it."""
    import pycolmap

    merged = pycolmap.Reconstruction()
    owner: dict[int, int] = {}
    with pycolmap.Database.open(db_path) as db:
        for cam in sorted(db.read_all_cameras(), key=lambda c: c.camera_id):
            merged.add_camera_with_trivial_rig(cam)
        for k, rec in enumerate(parts):
            for iid in sorted(rec.reg_image_ids()):
                if merged.exists_image(iid):
                    continue
                img = rec.images[iid]
                kp = np.asarray(db.read_keypoints(iid), dtype=np.float64)[:, :2]
                new = pycolmap.Image(name=img.name, keypoints=kp, camera_id=img.camera_id,
                                     image_id=iid)
                merged.add_image_with_trivial_frame(new, img.cam_from_world())
                owner[int(iid)] = k
    seeded = work / "merged_seed"
    seeded.mkdir(parents=True, exist_ok=True)
    tri = pycolmap.triangulate_points(merged, db_path, image_dir, seeded, clear_points=True,
                                      options=inc, refine_intrinsics=False)
    tri.write(seeded)
    out = work / "merged"
    out.mkdir(parents=True, exist_ok=True)
    recs = pycolmap.incremental_mapping(db_path, image_dir, out, inc, input_path=seeded)
    return (order_models(recs)[0] if recs else tri), owner


def track_groups(rec: Any, owner: dict[int, int], n_parts: int) -> tuple[np.ndarray,
                                                                          np.ndarray]:
    """(point row, group) of every observation of ``rec``'s 3D points, one row per (point,
    group) pair: the group is the former sub-model of the observing image (``owner``), or
    ``n_parts`` for an image the continued mapper registered."""
    rows, labels = [], []
    for k, pid in enumerate(sorted(rec.point3D_ids())):
        for el in rec.points3D[pid].track.elements:
            rows.append(k)
            labels.append(owner.get(int(el.image_id), n_parts))
    pairs = np.unique(np.stack([np.asarray(rows, np.int64), np.asarray(labels, np.int64)],
                               axis=1).reshape(-1, 2), axis=0)
    return pairs[:, 0], pairs[:, 1]


def track_connectivity(rec: Any, owner: dict[int, int], n_parts: int,
                       min_tracks: int) -> dict[str, Any]:
    """How feature tracks join the former sub-models of a merged model: tracks seen from
    images of two or more groups (sub-models, plus the images the continued mapper added),
    shared tracks per group pair, and the groups' components when two groups are linked by
    at least ``min_tracks`` shared tracks (one component = one model held together by
    observations, not only by the position priors)."""
    reg = sorted(rec.reg_image_ids())
    group_of = np.array([owner.get(int(i), n_parts) for i in reg], np.int64)
    n_groups = n_parts + int(np.any(group_of == n_parts))
    sizes = np.bincount(group_of, minlength=n_groups)[:n_groups]
    row, grp = track_groups(rec, owner, n_parts)
    n_pts = int(row.max()) + 1 if len(row) else 0
    inc = csr_matrix((np.ones(len(row)), (row, grp)), shape=(n_pts, n_groups))
    per_point = np.asarray(inc.sum(axis=1)).ravel()
    shared = (inc.T @ inc).toarray().astype(np.int64)
    links = [[a, b, int(shared[a, b])] for a in range(n_groups) for b in range(a + 1, n_groups)
             if shared[a, b] > 0]
    strong = csr_matrix((shared >= min_tracks).astype(np.int8))
    n_comp, label = connected_components(strong, directed=False)
    comp_images = np.bincount(label, weights=sizes, minlength=n_comp)
    return {"groups": sizes.tolist(), "added_by_mapper": int(sizes[n_parts])
            if n_groups > n_parts else 0,
            "points3D": n_pts, "cross_group_tracks": int(np.sum(per_point >= 2)),
            "cross_group_track_fraction": float(np.mean(per_point >= 2)) if n_pts else 0.0,
            "group_links": links, "min_shared_tracks": int(min_tracks),
            "components": int(n_comp),
            "largest_component_images": int(comp_images.max()) if n_comp else 0,
            "joined_by_tracks": bool(n_comp == 1)}


def rematch(db_path: Path, name_pairs: list[tuple[str, str]], opts: dict[str, Any],
            guided: bool, strong: int = 100) -> dict[str, Any]:
    """Match ``name_pairs`` again: pairs matched before are cleared first when ``guided``
    (COLMAP's guided matching: after the two-view geometry is estimated, features are
    matched again along it, which recovers matches the ratio test dropped), new pairs are
    matched either way; every round's pairs are appended to ``rematch_pairs.txt`` beside the
    database. Inlier counts of the pairs before and after (``strong``: the count of a strong
    pair)."""
    import pycolmap

    with pycolmap.Database.open(db_path) as db:
        ids = {im.name: im.image_id for im in db.read_all_images()}
        ab = [(ids[a], ids[b]) for a, b in name_pairs]
        before = [_inliers(db, a, b) for a, b in ab]
        known = [db.exists_matches(a, b) for a, b in ab]
        if guided:
            for (a, b), seen in zip(ab, known, strict=True):
                if seen:
                    db.delete_matches(a, b)
                    db.delete_inlier_matches(a, b)
    old = opts["matching"].guided_matching
    opts["matching"].guided_matching = guided
    try:
        with db_path.with_name("rematch_pairs.txt").open("a") as f:
            f.write("".join(f"{a} {b}\n" for a, b in name_pairs))
        match(db_path, "pairs", opts, name_pairs, pair_file="rematch_round.txt")
    finally:
        opts["matching"].guided_matching = old
        db_path.with_name("rematch_round.txt").unlink(missing_ok=True)
    with pycolmap.Database.open(db_path) as db:
        after = [_inliers(db, a, b) for a, b in ab]
    b, a = np.asarray(before, np.int64), np.asarray(after, np.int64)
    return {"pairs": len(ab), "new_pairs": int(len(ab) - sum(known)), "guided": guided,
            "inliers_before": int(b.sum()), "inliers_after": int(a.sum()),
            "strong_pairs_before": int((b >= strong).sum()),
            "strong_pairs_after": int((a >= strong).sum())}


def _inliers(db: Any, a: int, b: int) -> int:
    if not db.exists_two_view_geometry(a, b):
        return 0
    return int(db.read_two_view_geometry(a, b).inlier_matches.shape[0])
