"""The prior check (`recon.priors`): misplaced photos out, photos outside the model registered
again with their planned pose as the gate.

Ground truth: a COLMAP synthetic dataset (`pycolmap.synthesize_dataset`: 12 photos of one
camera around 400 points, exact keypoints and matches in the database; camera centres ~5
units from the origin). The model is the ground truth with two photos taken out and one
moved 2 units: the check must drop the moved one and register all three again at their true
centres. A photo whose known position (or planned rotation) is wrong must stay out.
"""

from __future__ import annotations

import numpy as np
import pycolmap

from skyplan.recon import priors

TOL = 0.25


def _dataset(tmp_path):
    opts = pycolmap.SyntheticDatasetOptions()
    opts.num_rigs, opts.num_cameras_per_rig, opts.num_frames_per_rig = 1, 1, 12
    opts.num_points3D = 400
    pycolmap.set_random_seed(0)
    db_path = tmp_path / "database.db"
    with pycolmap.Database.open(db_path) as db:
        gt = pycolmap.synthesize_dataset(opts, db)
    ids = sorted(gt.reg_image_ids())
    positions = {gt.images[i].name: np.asarray(gt.images[i].projection_center()) for i in ids}
    plan = {}
    for i in ids:
        T = np.eye(4)
        T[:3] = np.asarray(gt.images[i].cam_from_world().inverse().matrix())
        plan[gt.images[i].name] = T
    (tmp_path / "images").mkdir()
    return gt, ids, db_path, positions, plan


def _model(gt, ids):
    """Ground truth with photos ids[10], ids[11] out and ids[0] moved 2 units along x."""
    rec = pycolmap.Reconstruction(gt)
    for iid in ids[10:]:
        rec.deregister_frame(rec.images[iid].frame_id)
    frame = rec.frames[rec.images[ids[0]].frame_id]
    T = np.asarray(frame.rig_from_world.matrix(), float).copy()
    R = T[:, :3]
    T[:, 3] -= R @ np.array([2.0, 0.0, 0.0])         # centre c -> c + (2, 0, 0)
    frame.rig_from_world = pycolmap.Rigid3d(T)
    return rec


def _inc():
    inc = pycolmap.IncrementalPipelineOptions()
    inc.num_threads = 1
    inc.random_seed = 0
    return inc


def test_misplaced_photo_dropped_and_all_registered_again(tmp_path):
    gt, ids, db_path, positions, plan = _dataset(tmp_path)
    rec = _model(gt, ids)
    assert priors.misplaced(rec, positions, TOL) == [ids[0]]
    rec, st = priors.check_and_reregister(rec, db_path, tmp_path / "images", tmp_path / "w",
                                          positions, plan, _inc(), TOL, 10.0, 3, 0)
    assert st["dropped"] == 1 and st["registered"] == 3 and st["candidates"] == 3
    assert st["dropped_registered_again"] == 1 and st["misplaced_after"] == 0
    assert sorted(rec.reg_image_ids()) == ids
    for i in ids:
        err = np.linalg.norm(rec.images[i].projection_center() - gt.images[i].projection_center())
        assert err < 1e-3, (i, err)
    # the registered photos observe points again (inliers + triangulation)
    assert min(rec.images[i].num_points3D for i in (ids[0], ids[10], ids[11])) > 300


def test_wrong_prior_keeps_photo_out(tmp_path):
    """ids[10]'s known position 2 units off: its true pose is found but fails the centre
    check; ids[11]'s planned rotation turned 40° about its y axis: the gate rejects every
    correspondence. Both stay out; without the gate (GPS only) ids[11] registers."""
    gt, ids, db_path, positions, plan = _dataset(tmp_path)
    rec = _model(gt, ids)
    names = {i: gt.images[i].name for i in ids}
    positions[names[ids[10]]] = positions[names[ids[10]]] + np.array([0.0, 2.0, 0.0])
    a = np.radians(40.0)
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    plan[names[ids[11]]] = plan[names[ids[11]]].copy()
    plan[names[ids[11]]][:3, :3] = plan[names[ids[11]]][:3, :3] @ turn
    out, st = priors.check_and_reregister(pycolmap.Reconstruction(rec), db_path,
                                          tmp_path / "images", tmp_path / "w", positions, plan,
                                          _inc(), TOL, 10.0, 3, 0)
    assert st["registered_names"] == [names[ids[0]]]
    assert not {ids[10], ids[11]} & set(out.reg_image_ids())
    del plan[names[ids[11]]]
    out, st = priors.check_and_reregister(pycolmap.Reconstruction(rec), db_path,
                                          tmp_path / "images", tmp_path / "w2", positions, plan,
                                          _inc(), TOL, 10.0, 3, 0)
    assert st["registered_names"] == sorted([names[ids[0]], names[ids[11]]])


def test_prior_gate_angles():
    """Points on the keypoints' rays pass; points 15° off or behind the camera do not."""
    cam = pycolmap.Camera(model="SIMPLE_PINHOLE", width=200, height=100,
                          params=[100.0, 100.0, 50.0])
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    xy = np.array([[100.0, 50.0], [150.0, 50.0], [100.0, 50.0], [100.0, 50.0]])
    a = np.radians(15.0)
    xyz = np.array([[0, 0, 5.0], [2.5, 0, 5.0], [5 * np.sin(a), 0, 5 * np.cos(a)],
                    [0, 0, -5.0]]) + T[:3, 3]
    assert priors.prior_gate(xy, xyz, cam, T, 10.0).tolist() == [True, True, False, False]
    assert priors.prior_gate(xy, xyz, cam, T, 20.0).tolist() == [True, True, True, False]


def test_prior_check_is_deterministic(tmp_path):
    """Same model and database twice: the same photos at bit-identical poses."""
    gt, ids, db_path, positions, plan = _dataset(tmp_path)
    runs = []
    for k in range(2):
        rec, st = priors.check_and_reregister(_model(gt, ids), db_path, tmp_path / "images",
                                              tmp_path / f"w{k}", positions, plan, _inc(),
                                              TOL, 10.0, 3, 0)
        runs.append((st, {i: np.asarray(rec.images[i].cam_from_world().matrix())
                          for i in rec.reg_image_ids()}))
    assert runs[0][0] == runs[1][0]
    assert runs[0][1].keys() == runs[1][1].keys()
    assert all(np.array_equal(runs[0][1][i], runs[1][1][i]) for i in runs[0][1])
