"""Merging sub-models (`recon.sparse.merge_models`), the track connectivity of the result, and
rematching pairs (`recon.sparse.rematch`).

Ground truth: a COLMAP synthetic dataset (`pycolmap.synthesize_dataset`: 12 photos of one
camera, 400 points with known tracks, exact matches in the database), split into two
sub-models of 6 photos each. With the matches between the halves in the database the merged
model must hold all 12 photos and its tracks must cross the halves about as often as the
ground-truth tracks do; with those matches deleted the halves still share a frame, but no
track can join them and the figure must say so.
"""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest

from skyplan.recon import sparse


def _halves(tmp_path, cut: bool):
    opts = pycolmap.SyntheticDatasetOptions()
    opts.num_rigs, opts.num_cameras_per_rig, opts.num_frames_per_rig = 1, 1, 12
    opts.num_points3D, opts.track_length = 400, 4
    pycolmap.set_random_seed(0)
    db_path = tmp_path / "database.db"
    with pycolmap.Database.open(db_path) as db:
        gt = pycolmap.synthesize_dataset(opts, db)
        ids = sorted(gt.reg_image_ids())
        first = set(ids[:6])
        if cut:
            for a in ids:
                for b in ids:
                    if a < b and (a in first) != (b in first):
                        db.delete_matches(a, b)
                        db.delete_inlier_matches(a, b)
    parts = []
    for half in (ids[:6], ids[6:]):
        part = pycolmap.Reconstruction(gt)
        for iid in ids:
            if iid not in half:
                part.deregister_frame(part.images[iid].frame_id)
        parts.append(part)
    gt_cross = sum(len({el.image_id in first for el in gt.points3D[p].track.elements}) == 2
                   for p in gt.point3D_ids())
    return parts, db_path, first, gt_cross


def _merge(tmp_path, parts, db_path):
    inc = pycolmap.IncrementalPipelineOptions()
    inc.num_threads = 1
    inc.random_seed = 0
    (tmp_path / "images").mkdir()
    return sparse.merge_models(parts, db_path, tmp_path / "images", tmp_path / "work", inc)


def test_merge_joins_sub_models_by_tracks(tmp_path):
    parts, db_path, first, gt_cross = _halves(tmp_path, cut=False)
    assert [p.num_reg_images() for p in parts] == [6, 6] and gt_cross > 100
    rec, owner = _merge(tmp_path, parts, db_path)
    assert rec.num_reg_images() == 12
    assert owner == {iid: 0 if iid in first else 1 for iid in sorted(rec.reg_image_ids())}
    c = sparse.track_connectivity(rec, owner, 2, 30)
    assert c["groups"] == [6, 6] and c["added_by_mapper"] == 0
    assert c["cross_group_tracks"] >= 0.9 * gt_cross
    assert c["group_links"][0][:2] == [0, 1] and c["group_links"][0][2] >= 0.9 * gt_cross
    assert c["components"] == 1 and c["joined_by_tracks"]
    assert c["largest_component_images"] == 12


def test_merge_without_cross_matches_is_not_joined(tmp_path):
    parts, db_path, _, _ = _halves(tmp_path, cut=True)
    rec, owner = _merge(tmp_path, parts, db_path)
    c = sparse.track_connectivity(rec, owner, 2, 30)
    assert c["cross_group_tracks"] == 0 and c["group_links"] == []
    assert c["components"] == 2 and not c["joined_by_tracks"]
    assert c["largest_component_images"] == 6


@pytest.mark.parametrize("min_tracks, components", [(1, 1), (10**6, 3)])
def test_connectivity_threshold_and_added_images(tmp_path, min_tracks, components):
    """An image the continued mapper added (no owner) is a group of its own."""
    parts, db_path, first, _ = _halves(tmp_path, cut=False)
    rec, owner = _merge(tmp_path, parts, db_path)
    added = max(owner)
    del owner[added]
    c = sparse.track_connectivity(rec, owner, 2, min_tracks)
    assert c["groups"] == [6 - (added in first), 5 + (added in first), 1]
    assert c["added_by_mapper"] == 1
    assert c["components"] == components
    assert np.isclose(c["cross_group_track_fraction"],
                      c["cross_group_tracks"] / c["points3D"])


def test_rematch_restores_deleted_matches(tmp_path):
    """Synthetic photos seeing all 300 points: a pair whose matches were deleted gets all
    300 back as verified inliers; a guided rematch clears and matches known pairs again."""
    from skyplan.config import SkyplanConfig

    opts_ds = pycolmap.SyntheticDatasetOptions()
    opts_ds.num_rigs, opts_ds.num_cameras_per_rig, opts_ds.num_frames_per_rig = 1, 1, 6
    opts_ds.num_points3D = 300
    pycolmap.set_random_seed(0)
    db_path = tmp_path / "database.db"
    with pycolmap.Database.open(db_path) as db:
        pycolmap.synthesize_dataset(opts_ds, db)
        names = {im.image_id: im.name for im in db.read_all_images()}
        db.delete_matches(1, 2)
        db.delete_inlier_matches(1, 2)
        assert sparse._inliers(db, 1, 2) == 0
    opts = sparse.colmap_options(SkyplanConfig(), 6)
    st = sparse.rematch(db_path, [(names[1], names[2])], opts, guided=False)
    assert st["new_pairs"] == 1 and st["inliers_before"] == 0 and st["inliers_after"] == 300
    assert st["strong_pairs_after"] == 1
    st = sparse.rematch(db_path, [(names[1], names[2]), (names[1], names[3])], opts,
                        guided=True, strong=301)
    assert st["new_pairs"] == 0 and st["inliers_before"] == st["inliers_after"] == 600
    assert st["strong_pairs_after"] == 0
    assert not opts["matching"].guided_matching          # the option is restored
    lines = (tmp_path / "rematch_pairs.txt").read_text().splitlines()
    assert lines == [f"{names[1]} {names[2]}"] * 2 + [f"{names[1]} {names[3]}"]
    assert not (tmp_path / "rematch_round.txt").exists()


def test_wrongly_placed_photos_are_not_counted_consistent(tmp_path):
    """Two of 12 known positions moved 5 m: the Sim3 fit keeps the other 10 as inliers
    (within georegister_max_error_m = 1 m) and the report counts 10 consistent photos."""
    from skyplan.config import SkyplanConfig
    from skyplan.steps.reconstruct import _consistent

    opts = pycolmap.SyntheticDatasetOptions()
    opts.num_rigs, opts.num_cameras_per_rig, opts.num_frames_per_rig = 1, 1, 12
    opts.num_points3D = 200
    pycolmap.set_random_seed(0)
    with pycolmap.Database.open(tmp_path / "database.db") as db:
        gt = pycolmap.synthesize_dataset(opts, db)
    ids = sorted(gt.reg_image_ids())
    positions = {gt.images[i].name: np.asarray(gt.images[i].projection_center()) * 10.0
                 for i in ids}
    moved = [gt.images[i].name for i in ids[:2]]
    for name in moved:
        positions[name] = positions[name] + np.array([5.0, 0.0, 0.0])
    cfg = SkyplanConfig()
    ransac = pycolmap.RANSACOptions()
    ransac.random_seed = 0
    geo = sparse.georegister(gt, positions, "poses.json", ransac, cfg)
    assert geo["georegistered"] and geo["inliers"] == 10
    out = _consistent(geo, 12, 12)
    assert out == {"registered_consistent": 10, "registered_consistent_fraction": 10 / 12}
    assert _consistent({"georegistered": False}, 12, 12) == {}
