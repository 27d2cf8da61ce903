"""The prior check of a geo-registered model: photos placed far from their known position are
taken out, and every photo outside the model is registered against it again, guided by its
planned pose (issue 10).

Why: on repeated structure (the same facade seen from a street by a low, near-horizontal
view) the absolute-pose RANSAC of COLMAP's incremental mapper can lock on to the wrong facade;
the robust loss of the position priors then lets such a photo, and the neighbours it carries
along, stay metres away (district block b23: 24 of 399 photos 5-32 m from their position).

:func:`check_and_reregister`: (1) every registered photo whose centre lies more than
``tol_m`` from its known position is deregistered (:func:`misplaced`); (2) rounds of
:func:`register_with_prior` for each photo outside the model: its 2D-3D correspondences (its
verified inlier matches to registered photos whose keypoints observe a 3D point) are kept
when the 3D point, seen from the planned pose, lies within ``gate_deg`` of the keypoint's
viewing ray (a wrong facade misses by tens of degrees); COLMAP's LO-RANSAC absolute pose and
its refinement (``estimate_and_refine_absolute_pose``; observations only, the prior does not
enter the refinement) run on those, and the pose is accepted when it has the mapper's
``abs_pose_min_num_inliers`` inliers and ``abs_pose_min_inlier_ratio``, and its centre lies
within ``tol_m`` of the known position. Accepted photos get their inliers as observations;
after each round the verified matches are triangulated with every pose fixed
(``triangulate_points``), which gives the next round new 3D points. Without a planned
rotation (EXIF GPS only) the gate is off and the centre check alone decides.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def misplaced(rec: Any, positions: dict[str, np.ndarray], tol_m: float) -> list[int]:
    """Registered image ids whose centre lies more than ``tol_m`` from the known position."""
    out = []
    for iid in sorted(rec.reg_image_ids()):
        im = rec.images[iid]
        p = positions.get(im.name)
        if p is not None and np.linalg.norm(im.projection_center() - p) > tol_m:
            out.append(int(iid))
    return out


def _pairs_of(db: Any, min_inliers: int) -> dict[int, list[int]]:
    """image id -> partner ids of its verified pairs (>= ``min_inliers``), sorted."""
    import pycolmap

    pair_ids, inliers = db.read_two_view_geometry_num_inliers()
    out: dict[int, list[int]] = {}
    for p, n in zip(pair_ids, inliers, strict=True):
        if n >= min_inliers:
            a, b = pycolmap.pair_id_to_image_pair(int(p))
            out.setdefault(int(a), []).append(int(b))
            out.setdefault(int(b), []).append(int(a))
    return {k: sorted(v) for k, v in out.items()}


def observed(rec: Any, iid: int) -> np.ndarray:
    """3D point id per keypoint of registered image ``iid`` (-1: none)."""
    im = rec.images[iid]
    p3d = np.full(im.num_points2D(), -1, np.int64)
    idx = np.asarray(im.get_observation_point2D_idxs(), np.int64)
    if len(idx):
        p3d[idx] = [p.point3D_id for p in im.get_observation_points2D()]
    return p3d


def correspondences(db: Any, rec: Any, iid: int, partners: list[int],
                    cache: dict[int, np.ndarray] | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(keypoint index in ``iid``, 3D point id) of every verified inlier match of ``iid`` to
    a registered partner keypoint that observes a 3D point, unique rows, sorted (``cache``:
    :func:`observed` per partner, kept while the model does not change)."""
    kp, pid = [], []
    reg = set(rec.reg_image_ids())
    cache = {} if cache is None else cache
    for j in partners:
        if j not in reg:
            continue
        m = np.asarray(db.read_two_view_geometry(iid, j).inlier_matches, np.int64)
        if len(m) == 0:
            continue
        if j not in cache:
            cache[j] = observed(rec, j)
        p3d = cache[j]
        hit = p3d[m[:, 1]] >= 0
        kp.append(m[hit, 0])
        pid.append(p3d[m[hit, 1]])
    if not kp:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    rows = np.unique(np.stack([np.concatenate(kp), np.concatenate(pid)], axis=1), axis=0)
    return rows[:, 0], rows[:, 1]


def prior_gate(xy: np.ndarray, xyz: np.ndarray, camera: Any, world_T_cam: np.ndarray,
               gate_deg: float) -> np.ndarray:
    """Correspondences whose 3D point, seen from the planned pose (OpenCV camera-to-world),
    lies within ``gate_deg`` of the keypoint's viewing ray (and in front of the camera)."""
    R, c = world_T_cam[:3, :3], world_T_cam[:3, 3]
    pc = (xyz - c) @ R                              # world -> camera: R^T (X - c)
    ray = np.concatenate([np.asarray(camera.cam_from_img(xy), float).reshape(-1, 2),
                          np.ones((len(xy), 1))], axis=1)
    cos = np.einsum("nc,nc->n", pc, ray) / np.maximum(
        np.linalg.norm(pc, axis=1) * np.linalg.norm(ray, axis=1), 1e-12)
    return (pc[:, 2] > 0) & (cos >= np.cos(np.radians(gate_deg)))


def register_with_prior(rec: Any, db: Any, iid: int, partners: list[int], position: np.ndarray,
                        world_T_cam: np.ndarray | None, inc: Any, tol_m: float,
                        gate_deg: float, seed: int, cache: dict[int, np.ndarray] | None = None,
                        min_inliers: int = 0) -> dict[str, Any]:
    """Absolute pose of unregistered image ``iid`` against ``rec``'s 3D points, gated by its
    planned pose (module docstring; ``min_inliers``: the inliers it needs, 0 = the mapper's
    ``abs_pose_min_num_inliers``). Returns the outcome; on success also the pose, and the
    (keypoint, 3D point) inliers, one per keypoint and per point."""
    import pycolmap

    need = int(min_inliers or inc.mapper.abs_pose_min_num_inliers)
    kp, pid = correspondences(db, rec, iid, partners, cache)
    out: dict[str, Any] = {"image_id": int(iid), "correspondences": int(len(kp)), "ok": False}
    if len(kp) < need:
        return {**out, "why": "too few 2D-3D correspondences"}
    xy = np.asarray(db.read_keypoints(iid), np.float64)[kp, :2]
    xyz = np.stack([rec.points3D[int(p)].xyz for p in pid])
    cam_id = db.read_image(iid).camera_id
    if not rec.exists_camera(cam_id):
        return {**out, "why": "its camera is not in the model"}
    camera = rec.cameras[cam_id]
    if world_T_cam is not None:
        keep = prior_gate(xy, xyz, camera, world_T_cam, gate_deg)
        kp, pid, xy, xyz = kp[keep], pid[keep], xy[keep], xyz[keep]
    out["gated"] = int(len(kp))
    if len(kp) < need:
        return {**out, "why": "too few correspondences agree with the planned pose"}
    est = pycolmap.AbsolutePoseEstimationOptions()
    est.ransac.max_error = inc.mapper.abs_pose_max_error
    est.ransac.min_inlier_ratio = inc.mapper.abs_pose_min_inlier_ratio
    est.ransac.random_seed = seed
    res = pycolmap.estimate_and_refine_absolute_pose(xy, xyz, camera, est,
                                                     pycolmap.AbsolutePoseRefinementOptions())
    if not res:
        return {**out, "why": "no absolute pose"}
    mask = np.asarray(res["inlier_mask"], bool).ravel()
    pose = res["cam_from_world"]
    T = np.asarray(pose.matrix(), float)
    centre = -T[:, :3].T @ T[:, 3]
    err = float(np.linalg.norm(centre - position))
    out.update(inliers=int(mask.sum()), centre_error_m=round(err, 4))
    if mask.sum() < need or \
            mask.mean() < inc.mapper.abs_pose_min_inlier_ratio:
        return {**out, "why": "too few inliers"}
    if err > tol_m:
        return {**out, "why": "pose far from the known position"}
    ik, ip = kp[mask], pid[mask]
    _, first = np.unique(ik, return_index=True)
    ik, ip = ik[np.sort(first)], ip[np.sort(first)]
    _, first = np.unique(ip, return_index=True)
    return {**out, "ok": True, "pose": pose, "obs": (ik[np.sort(first)], ip[np.sort(first)])}


def _add(rec: Any, db: Any, iid: int, pose: Any, obs: tuple[np.ndarray, np.ndarray]) -> None:
    """Register ``iid`` in ``rec`` at ``pose`` with its inlier observations."""
    import pycolmap

    if rec.exists_image(iid):
        fid = rec.images[iid].frame_id
        rec.frames[fid].rig_from_world = pose
        rec.register_frame(fid)
    else:
        dbim = db.read_image(iid)
        kp = np.asarray(db.read_keypoints(iid), np.float64)[:, :2]
        new = pycolmap.Image(name=dbim.name, keypoints=kp, camera_id=dbim.camera_id,
                             image_id=iid)
        rec.add_image_with_trivial_frame(new, pose)
    for k, p in zip(*obs, strict=True):
        rec.add_observation(int(p), pycolmap.TrackElement(iid, int(k)))


def drop_misplaced(rec: Any, positions: dict[str, np.ndarray], tol_m: float) -> list[str]:
    """Deregister the :func:`misplaced` images of ``rec``; their names."""
    out = misplaced(rec, positions, tol_m)
    names = [rec.images[i].name for i in out]
    for iid in out:
        rec.deregister_frame(rec.images[iid].frame_id)
    return sorted(names)


def check_and_reregister(rec: Any, db_path: Path, image_dir: Path, work: Path,
                         positions: dict[str, np.ndarray],
                         plan: dict[str, np.ndarray], inc: Any, tol_m: float,
                         gate_deg: float, rounds: int, seed: int,
                         dropped: list[str] | None = None, min_inliers: int = 0
                         ) -> tuple[Any, dict[str, Any]]:
    """The module's prior check on geo-registered ``rec`` (``plan``: name -> planned
    world_T_cam, may be empty): returns the model and what was dropped and registered.
    ``dropped``: names :func:`drop_misplaced` already took out (then it is not run again)."""
    import pycolmap

    dropped = drop_misplaced(rec, positions, tol_m) if dropped is None else dropped
    with pycolmap.Database.open(db_path) as db:
        names = {im.image_id: im.name for im in db.read_all_images()}
        partners = _pairs_of(db, inc.min_num_matches)
    done: list[dict[str, Any]] = []
    tried, why = 0, {}
    r = 0
    for r in range(rounds):
        reg = set(rec.reg_image_ids())
        todo = [i for i in sorted(names) if i not in reg and names[i] in positions
                and i in partners]
        tried = max(tried, len(todo))
        added, why = [], {}
        cache: dict[int, np.ndarray] = {}
        with pycolmap.Database.open(db_path) as db:
            for iid in todo:
                res = register_with_prior(rec, db, iid, partners[iid], positions[names[iid]],
                                          plan.get(names[iid]), inc, tol_m, gate_deg, seed,
                                          cache, min_inliers)
                if res["ok"]:
                    _add(rec, db, iid, res.pop("pose"), res.pop("obs"))
                    added.append({**res, "name": names[iid], "round": r})
                else:
                    why[res["why"]] = why.get(res["why"], 0) + 1
        if not added:
            break
        done += added
        out = work / f"prior_round{r}"
        out.mkdir(parents=True, exist_ok=True)
        rec = pycolmap.triangulate_points(rec, db_path, image_dir, out, clear_points=False,
                                          options=inc, refine_intrinsics=False)
    again = misplaced(rec, positions, tol_m)
    return rec, {"tolerance_m": tol_m, "gate_deg": gate_deg,
                 "min_inliers": int(min_inliers or inc.mapper.abs_pose_min_num_inliers),
                 "dropped": len(dropped),
                 "dropped_names": sorted(dropped), "candidates": tried,
                 "registered": len(done),
                 "registered_names": sorted(d["name"] for d in done),
                 "dropped_registered_again": len(set(dropped) & {d["name"] for d in done}),
                 "rounds": r + 1 if rounds else 0,
                 "not_registered": dict(sorted(why.items())), "misplaced_after": len(again)}
