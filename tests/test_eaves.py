"""Eave undersides: the planner must find the low, close, up-looking views that cover them.

Perfect-knowledge voxels of the built-in pavilion (lower eave underside at z = 3.2 m, 2 m
overhang) at coarse settings (d ≈ 8 m, 0.5 m occupancy voxels). With the gimbal at +30° and
incidence ≤ 60°, the only valid views of the underside are at ray elevation ≥ 30°, i.e. from
a camera a few metres away, just above the altitude floor and just outside the roof edge,
with the target off the image centre. Before the fix (target on the optical axis, fixed
repair distances ≥ 0.4 d, one target per stand-off spacing²) the eave frac_ge3 was 0.05.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import tests.voxel_fixtures as vf
from skyplan.config import SkyplanConfig
from skyplan.geometry.coverage import coverage_on_mesh
from skyplan.scenes import load_scene
from skyplan.steps import viewpoints as vp
from skyplan.workspace import Workspace

BASE = {"planning": {"gsd_m": 0.00086, "voxel_size_m": 0.2, "occupancy_voxel_m": 0.5},
        # perfect voxels have exact normals: no margin for the fused normals' error
        "viewpoints": {"coverage_samples": 6000, "incidence_margin_deg": 0.0}}
OLD = {"offaxis_aim": False, "altitude_clamp": False, "densify_factor": 1.0,
       "pool_normal_views": 0}
# measured 0.100 (0.13 before views seeing < 4 m² were dropped as unlinkable; old planner: 0.05)
EAVE_MIN_FRAC_GE3 = 0.09


def _cfg(**vpo) -> SkyplanConfig:
    d = json.loads(json.dumps(BASE))
    d["viewpoints"].update(vpo)
    return SkyplanConfig.model_validate(d)


@pytest.fixture(scope="module")
def pav(tmp_path_factory):
    ws = Workspace(tmp_path_factory.mktemp("eaves") / "ws")
    ws.root.mkdir()
    cfg = _cfg()
    ws.save_config(cfg)
    vf.write_scene_voxels(ws, "pavilion", cfg)
    out = (ws, load_scene(ws))
    return (*out, _plan(out, cfg))               # the default plan, shared by the tests


def _plan(pav, cfg):
    ws, sc = pav[:2]
    vs = vp.run(ws, cfg).viewpoints
    rep = coverage_on_mesh(sc.vertices, sc.triangles, sc.labels, sc.label_names, vs, cfg)
    return vs, rep["per_region"]


def test_eave_underside_is_covered_by_low_offaxis_views(pav):
    cfg = _cfg()
    vs, per = pav[2]
    assert per["eave_underside"]["frac_ge3"] >= EAVE_MIN_FRAC_GE3
    assert per["facade"]["frac_ge3"] >= 0.9 and per["roof"]["frac_ge3"] >= 0.9
    # the eave views (lower eave 3.2 m, upper 4.6 m): up-looking, within the gimbal, target
    # at or above the image centre, camera below the eave on the true ray
    up = [v for v in vs.viewpoints if v.normal[2] < -0.7 and v.target[2] > 2.8]
    assert len(up) >= 5
    for v in up:
        assert 0 < v.pitch_deg <= cfg.drone.gimbal_pitch_max_deg + 1e-6
        assert cfg.drone.min_altitude_m <= v.position[2] < v.target[2]
        ray = np.subtract(v.target, v.position)
        el = np.degrees(np.arcsin(ray[2] / np.linalg.norm(ray)))
        assert el >= v.pitch_deg - 1e-6                # off-axis: the ray is steeper
    steep = [v for v in up if v.pitch_deg > cfg.drone.gimbal_pitch_max_deg - 1e-3]
    assert steep, "no eave view uses the full gimbal range"
    m = vs.meta
    assert m["densified_targets"] > 0 and m["densified_feasible"] > 0


def test_old_pose_model_misses_the_eave(pav):
    """Ablation: with the pre-fix pose model the same scene leaves the eave uncovered."""
    _, per_old = _plan(pav, _cfg(**OLD))
    _, per_new = pav[2]
    assert per_new["eave_underside"]["frac_ge3"] >= per_old["eave_underside"]["frac_ge3"] + 0.05
