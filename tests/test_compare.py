"""`skyplan compare`: the table's numbers come from each workspace's artifacts; missing parts
are "—"; a non-workspace is an error line; JSON, Markdown and plots are written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from skyplan.formats.images import PoseRecord, write_poses
from skyplan.formats.routes import DroneRoute, Routes, Sortie, Waypoint, write_routes
from skyplan.workspace import Workspace, file_digest, write_json
from tests.box_scene import write_box_scene
from tests.util import run_cli


def _routes() -> Routes:
    def sortie(n, length, dur):
        wps = [Waypoint((float(i), 0.0, 10.0), i, 90.0, -90.0) for i in range(n)]
        return Sortie(waypoints=wps, length_m=length, duration_s=dur)

    return Routes(drones=[
        DroneRoute("A", (-25.0, -25.0, 0.0), [sortie(3, 120.0, 600.0), sortie(2, 80.0, 300.0)]),
        DroneRoute("B", (25.0, -25.0, 0.0), [sortie(4, 150.0, 840.0)])])


def _evaluated_ws(tmp: Path) -> Path:
    root = tmp / "lawn"
    cfg = tmp / "small.yaml"
    cfg.write_text("viewpoints:\n  coverage_samples: 3000\n")  # keep recomputed coverage quick
    run_cli("init", root, "--config", cfg, check=True)
    write_box_scene(root)
    run_cli("baseline", root, "-p", "lawnmower", check=True)
    ws = Workspace(root)
    write_routes(ws.routes, _routes())
    ws.poses.parent.mkdir(parents=True, exist_ok=True)
    write_poses(ws.poses, [PoseRecord(f"{i:05d}.jpg", i, "A", 0, np.eye(4), np.eye(3), 64, 48)
                           for i in range(5)])
    region = {"area_m2": 50.0, "frac_ge1": 0.6, "frac_ge3": 0.25, "frac_h_ge3": 0.2}
    write_json(ws.coverage_report, {"surfaces": {"gt": {
        "area_m2": 300.0, "n_samples": 5000, "frac_ge1": 0.9, "frac_ge3": 0.71,
        "frac_h_ge3": 0.66, "gsd_hist": {}, "incidence_hist": {},
        "per_region": {"facade": region, "eave_underside": dict(region, frac_ge3=0.05),
                       "ground": dict(region, frac_ge3=0.99)}}}})
    write_json(ws.manifest_path("coverage"), {
        "step": "coverage", "inputs": {"viewpoints.json": file_digest(ws.viewpoints)}})
    write_json(ws.eval_report, {
        "tau_m": 0.1, "error_mean_m": 0.03, "error_median_m": 0.021, "error_p90_m": 0.08,
        "accuracy": 0.93, "completeness": 0.81, "fscore": 0.866, "registered_images": 90,
        "captured_images": 98, "mean_reprojection_error_px": 0.7,
        "per_region": {"facade": {"completeness": 0.7, "error_median_m": 0.03}},
        "structure": {"accuracy": 0.95, "completeness": 0.6, "fscore": 0.7355},
        "histogram": {"bin_edges_m": [0.0, 0.01, 0.02, 0.05, 0.1], "counts": [10, 30, 40, 20]}})
    return root


def test_compare_table_json_markdown_plots(tmp_path):
    a = _evaluated_ws(tmp_path)
    b = tmp_path / "bare"  # a workspace with viewpoints only, no scene: coverage unknown
    run_cli("init", b, check=True)
    src = json.loads((a / "viewpoints.json").read_text())
    src["source"] = "oblique"
    src["viewpoints"] = src["viewpoints"][:7]
    (b / "viewpoints.json").write_text(json.dumps(src))
    out_json, out_md, plots = tmp_path / "c.json", tmp_path / "c.md", tmp_path / "plots"
    proc = run_cli("compare", a, b, "--json", out_json, "--markdown", out_md, "--plots", plots)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out_json.read_text())
    wa, wb = data["workspaces"]
    n_lawn = len(json.loads((a / "viewpoints.json").read_text())["viewpoints"])
    assert wa["n_images"] == n_lawn and wb["n_images"] == 7
    assert wa["source"] == "lawnmower" and wb["source"] == "oblique"
    assert wa["flight_length_m"] == 350.0 and wa["makespan_s"] == 900.0
    assert wa["n_sorties"] == 3 and wa["drone_time_s"] == {"A": 900.0, "B": 840.0}
    assert wa["coverage"]["frac_ge3"] == 0.71 and wa["coverage_source"] == "report"
    assert wa["per_region"]["eave_underside"]["frac_ge3"] == 0.05
    assert wa["evaluation"]["error_median_m"] == 0.021 and wa["evaluation"]["fscore"] == 0.866
    for key in ("flight_length_m", "makespan_s", "coverage", "evaluation"):
        assert wb[key] is None
    md = out_md.read_text()
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in md.splitlines() if line.startswith("| ")}
    assert rows["images (viewpoints)"] == [str(n_lawn), "7"]
    assert rows["fleet makespan"] == ["15.0 min", "—"]
    assert rows["flight time A"] == ["15.0 min", "—"]
    assert rows["GT covered, >= 3 views"] == ["71.0 %", "—"]
    assert rows["eave_underside: >= 3 views"] == ["5.0 %", "—"]
    # structure = facade + eave underside (ground left out), area-weighted: (25 + 5) / 2
    assert rows["structure, >= 3 views"] == ["15.0 %", "—"]
    assert abs(wa["structure"]["frac_ge3"] - 0.15) < 1e-12 and wb["structure"] is None
    assert rows["images registered (SfM)"] == ["90", "—"]
    assert rows["error median"] == ["21.0 mm", "—"] and rows["F-score"] == ["0.866", "—"]
    assert rows["structure: completeness"] == ["60.0 %", "—"]
    assert rows["structure: F-score"] == ["0.736", "—"]
    assert "ground: >= 3 views" not in rows  # the key regions only (all are in the JSON)
    assert (plots / "error_distribution.png").stat().st_size > 1000
    assert (plots / "coverage_heatmaps.png").stat().st_size > 1000
    assert "lawnmower" in proc.stdout and "71.0 %" in proc.stdout


def test_compare_error_line_for_non_workspace_and_stale_coverage(tmp_path):
    a = _evaluated_ws(tmp_path)
    run_cli("baseline", a, "-p", "orbit", check=True)  # viewpoints changed: report is stale
    nope = tmp_path / "not-a-workspace"
    nope.mkdir()
    proc = run_cli("compare", a, nope, "--json", tmp_path / "c.json")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()  # summaries, then the one error line
    assert [ln for ln in lines if ln.startswith("error:")] == lines[-1:] == [
        f"error: {nope}: not a skyplan workspace (no skyplan.yaml) — pass skyplan workspace "
        "folders"]
    assert "orbit" in proc.stdout  # the table is still printed for the valid workspace
    data = json.loads((tmp_path / "c.json").read_text())
    wa, wn = data["workspaces"]
    assert wn["error"] and wn["n_images"] is None
    assert wa["coverage_source"] in ("computed", "report (stale)")
    if wa["coverage_source"] == "report (stale)":
        assert any("predates" in n for n in wa["notes"])
    else:
        assert wa["coverage"]["frac_ge3"] != 0.71


def test_compare_function_api(tmp_path):
    from skyplan.compare import compare

    a = _evaluated_ws(tmp_path)
    res = compare([a, tmp_path / "missing"])
    assert [w.name for w in res.valid] == ["lawn"]
    assert res.error_lines() == [f"{tmp_path / 'missing'}: not a skyplan workspace "
                                 "(no skyplan.yaml)"]
    labels = [r[0] for r in res.rows()]
    assert labels.index("images (viewpoints)") < labels.index("error median")
    md = res.to_markdown()
    assert md.startswith("| metric | lawn |") and "error:" in md
    table = res.to_rich()
    assert table.row_count == len(res.rows())
    assert res.to_dict()["table"]["headers"] == ["metric", "lawn"]
    assert json.loads(res.render("json"))["workspaces"][0]["n_sorties"] == 3
    assert res.valid[0].n_captured == 5   # capture's poses.json (a list) read by its reader
    assert res.render("markdown") == md
    assert np.isclose(res.valid[0].evaluation["accuracy"], 0.93)
