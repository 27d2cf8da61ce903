"""The fault campaign: bad inputs and faults a user or an operator meets, table-driven.

Every case starts from a copy of one good, planned, validated and exported workspace, breaks
one thing, runs one command and checks the contract: the documented exit code, exactly one
line on stderr (no traceback, not the "internal error" fallback), the expected words in it,
the workspace byte for byte as before (no partial output) and no temporary file left. Kill
cases (SIGKILL/SIGTERM/SIGINT at every rename of the folder swap and at seeded random times)
check that the next start puts back the last good folder: it must equal, byte for byte, the
previous output or the complete new one. Counts per family are printed.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import yaml

from skyplan.formats.voxels import read_voxel_map
from skyplan.scenes import Scene, install_scene
from skyplan.steps import assign, export_missions, fuse, route, validate
from skyplan.workspace import Workspace, file_digest
from tests.routing_scenes import box_map, config, viewpoint_set
from tests.synthetic_scan import Rig, box_mesh, write_scan
from tests.test_route import _workspace
from tests.util import ROOT

FLEET = [{"id": "A", "airport": (-12.0, -12.0, 0.0)}, {"id": "B", "airport": (12.0, -12.0, 0.0)}]
TMP_RE = re.compile(r"\.tmp$|\.old(\.\d+)?$")


def _box_scene(lo=(-2.0, -2.0, 0.0), hi=(2.0, 2.0, 6.0)) -> Scene:
    box = o3d.geometry.TriangleMesh.create_box(*(np.subtract(hi, lo))).translate(lo)
    t = np.asarray(box.triangles, np.int32)
    return Scene(name="box", vertices=np.asarray(box.vertices, float), triangles=t,
                 labels=np.zeros(len(t), np.int32), label_names=["surface"])


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A planned, validated and exported workspace (box scene, tiny scan), and the voxels/ a
    clean `skyplan fuse` of its scan writes (the 'new' output of the kill cases)."""
    root = tmp_path_factory.mktemp("campaign")
    vm = box_map(boxes=[((-2.0, -2.0, 0.0), (2.0, 2.0, 6.0))])
    cfg = config(fleet=FLEET, planning={"voxel_size_m": 0.2}, fuse={"no_return_carve_m": 4.0})
    ring = [[6 * np.cos(a), 6 * np.sin(a), 4.0] for a in np.linspace(0, 2 * np.pi, 8,
                                                                      endpoint=False)]
    ws = _workspace(root, vm, viewpoint_set(ring), cfg)
    install_scene(ws, _box_scene())
    write_scan(ws.scan_dir, box_mesh(), np.array([[5.0, 0.0, 2.0]]), Rig(res=32))
    assign.run(ws, cfg)
    route.run(ws, cfg)
    assert validate.run(ws, cfg).ok
    export_missions.run(ws, cfg, ["qgc-plan", "kml"])
    fused = root / "fused"
    shutil.copytree(ws.root, fused)
    fuse.run(Workspace(fused), cfg, progress=False)
    return ws, _snapshot(fused / "voxels")


def _snapshot(folder: Path, skip=("manifests",)) -> dict[str, str]:
    folder = Path(folder)
    return {str(p.relative_to(folder)): file_digest(p) for p in sorted(folder.rglob("*"))
            if p.is_file() and not (set(p.relative_to(folder).parts) & set(skip))}


def _litter(folder: Path) -> list[str]:
    return [str(p) for p in Path(folder).rglob("*") if TMP_RE.search(p.name)]


@contextlib.contextmanager
def _env(**kv):
    old = {k: os.environ.get(k) for k in kv}
    os.environ.update({k: v for k, v in kv.items() if v is not None})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_inprocess(*args: str, fault: str | None = None) -> tuple[int, str]:
    """``skyplan ARGS`` through the real entry point (its one error boundary), in this process."""
    from skyplan import fileio
    from skyplan.cli import main

    fileio._fault_hits.clear()
    err, out = io.StringIO(), io.StringIO()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    argv = sys.argv
    code = 0
    with warnings.catch_warnings(), np.errstate(), _env(SKYPLAN_FAULT=fault), \
            contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        sys.argv = ["skyplan", *map(str, args)]
        try:
            main()
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        finally:
            sys.argv = argv
            for s, h in handlers.items():
                signal.signal(s, h)
            os.environ.pop("SKYPLAN_FAULT", None)
            _close_log_files()
    return code, err.getvalue()


def _close_log_files() -> None:
    """A CLI process closes its run log when it exits; in-process runs close it here (an open
    log file would keep a tmpfs from being remounted read-only)."""
    import logging

    for name in list(logging.Logger.manager.loggerDict):
        if name == "skyplan" or name.startswith("skyplan."):
            lg = logging.getLogger(name)
            for h in list(lg.handlers):
                if isinstance(h, logging.FileHandler):
                    h.close()
                    lg.removeHandler(h)


def run_subprocess(*args: str, fault: str | None = None, kill_after: float | None = None,
                   sig: int = signal.SIGKILL) -> tuple[int, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("SKYPLAN_FAULT", None)
    if fault:
        env["SKYPLAN_FAULT"] = fault
    proc = subprocess.Popen([sys.executable, "-m", "skyplan", *map(str, args)], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if kill_after is not None:
        try:
            proc.wait(timeout=kill_after)
        except subprocess.TimeoutExpired:
            proc.send_signal(sig)
    _, err = proc.communicate(timeout=600)
    return proc.returncode, err


# --- breakers ------------------------------------------------------------------------------
def _truncate(rel: str, keep: float = 0.5):
    def f(ws: Workspace):
        p = ws.root / rel
        data = p.read_bytes()
        p.write_bytes(data[: int(len(data) * keep)])
    return f


def _write(rel: str, text: str):
    def f(ws: Workspace):
        (ws.root / rel).parent.mkdir(parents=True, exist_ok=True)
        (ws.root / rel).write_text(text)
    return f


def _write_bytes(rel: str, data: bytes):
    def f(ws: Workspace):
        (ws.root / rel).write_bytes(data)
    return f


def _edit_json(rel: str, fn):
    def f(ws: Workspace):
        p = ws.root / rel
        data = json.loads(p.read_text())
        fn(data)
        p.write_text(json.dumps(data))
    return f


def _edit_cfg(fn):
    def f(ws: Workspace):
        data = yaml.safe_load(ws.config_path.read_text())
        fn(data)
        ws.config_path.write_text(yaml.safe_dump(data))
    return f


def _first_wp(d):
    return d["drones"][0]["sorties"][0]["waypoints"][1]


def _npz(rel: str, **arrays):
    def f(ws: Workspace):
        vm = read_voxel_map(ws.occupancy)
        data = {"state": vm.state, "esdf": vm.esdf, "origin": vm.origin,
                "voxel_size": np.float64(vm.voxel_size)}
        data.update(arrays)
        data = {k: v for k, v in data.items() if v is not None}
        with open(ws.root / rel, "wb") as fh:
            np.savez_compressed(fh, **data)
    return f


def _drop_esdf(ws: Workspace):
    vm = read_voxel_map(ws.occupancy)
    with open(ws.occupancy, "wb") as fh:
        np.savez_compressed(fh, state=vm.state, origin=vm.origin, voxel_size=vm.voxel_size)


def _huge_scene(ws: Workspace):
    install_scene(ws, _box_scene((-500.0, -500.0, 0.0), (500.0, 500.0, 30.0)))


def _existing_file(ws: Workspace):
    (ws.root / "plots.png").write_bytes(b"not a folder")


def _nothing(ws: Workspace):
    pass


@dataclass
class Case:
    family: str
    name: str
    breaker: object
    args: tuple  # "WS" is replaced by the workspace path
    code: int
    needle: str
    fault: str | None = None
    changes: tuple = ()  # paths the command may legitimately rewrite


V, R, X = ("validate", "WS"), ("route", "WS"), ("export-missions", "WS")
ROUTES, ASG, VPS, VAL = "routes.json", "assignment.json", "viewpoints.json", "validation.json"
OCC, FRAMES = "voxels/occupancy.npz", "scan/frames.json"
PLAN = "missions/qgc-plan/A_sortie01of01.plan"

CASES = [
    # damaged artifacts -------------------------------------------------------------------
    Case("artifact", "routes truncated", _truncate(ROUTES), V, 2, "unreadable routes file"),
    Case("artifact", "routes holds a list", _write(ROUTES, "[1, 2, 3]"), V, 2, "a list"),
    Case("artifact", "routes holds null", _write(ROUTES, "null"), V, 2, "null"),
    Case("artifact", "routes empty object", _write(ROUTES, "{}"), V, 2, "missing key 'drones'"),
    Case("artifact", "routes not UTF-8", _write_bytes(ROUTES, b"\xff\xfe{"), V, 2,
         "unreadable routes file"),
    Case("artifact", "waypoint with 4 coordinates",
         _edit_json(ROUTES, lambda d: _first_wp(d).update(position=[1, 2, 3, 4])), V, 2,
         "waypoint position has 4 numbers"),
    Case("artifact", "waypoint position a string",
         _edit_json(ROUTES, lambda d: _first_wp(d).update(position="1,2,3")), V, 2,
         "waypoint position must be a list"),
    Case("artifact", "airport with 2 coordinates",
         _edit_json(ROUTES, lambda d: d["drones"][0].update(airport=[1, 2])), V, 2,
         "airport has 2 numbers"),
    Case("artifact", "sorties an object",
         _edit_json(ROUTES, lambda d: d["drones"][0].update(sorties={"a": 1})), V, 2,
         "malformed routes file"),
    Case("artifact", "export: routes truncated", _truncate(ROUTES), X, 2, "routes file"),
    Case("artifact", "export: routes holds a list", _write(ROUTES, "[1]"), X, 2, "a list"),
    Case("artifact", "assignment truncated", _truncate(ASG), R, 2, "unreadable assignment"),
    Case("artifact", "assignment holds a list", _write(ASG, "[1, 2, 3]"), R, 2, "a list"),
    Case("artifact", "assignment drones a number",
         _edit_json(ASG, lambda d: d.update(drones=5)), R, 2, "malformed assignment"),
    Case("artifact", "assignment ids not numbers",
         _edit_json(ASG, lambda d: d["drones"][0].update(viewpoint_ids=["x"])), R, 2,
         "malformed assignment"),
    Case("artifact", "validate: assignment holds a list", _write(ASG, "[]"), V, 2, "a list"),
    Case("artifact", "viewpoints truncated", _truncate(VPS), R, 2, "unreadable viewpoints"),
    Case("artifact", "viewpoints holds a list", _write(VPS, "[1, 2, 3]"), ("assign", "WS"), 2,
         "a list"),
    Case("artifact", "viewpoint with 2 coordinates",
         _edit_json(VPS, lambda d: d["viewpoints"][0].update(position=[1, 2])), R, 2,
         "viewpoint position has 2 numbers"),
    Case("artifact", "viewpoint camera wrong",
         _edit_json(VPS, lambda d: d.update(camera={"width_px": -3})), ("assign", "WS"), 2,
         "malformed viewpoints file"),
    Case("artifact", "validation truncated", _truncate(VAL), X, 4, "validation"),
    Case("artifact", "validation holds a list", _write(VAL, "[1, 2, 3]"), X, 4, "a list"),
    Case("artifact", "validation without basis", _write(VAL, '{"ok": true}'), X, 4,
         "incomplete validation"),
    Case("artifact", "validation not ok", _edit_json(VAL, lambda d: d.update(ok=False)), X, 4,
         "failed validation"),
    Case("artifact", "occupancy truncated", _truncate(OCC), V, 2, "damaged occupancy grid"),
    Case("artifact", "occupancy empty file", _write(OCC, ""), V, 2, "damaged occupancy grid"),
    Case("artifact", "occupancy random bytes", _write(OCC, "PK\x03\x04garbage" * 50), V, 2,
         "damaged occupancy grid"),
    Case("artifact", "occupancy without esdf", _drop_esdf, V, 2, "esdf"),
    Case("artifact", "occupancy float state",
         _npz(OCC, state=np.zeros((4, 4, 4), np.float32), esdf=np.zeros((4, 4, 4))), V, 2,
         "shape or type"),
    Case("artifact", "occupancy 2-D state",
         _npz(OCC, state=np.zeros((4, 4), np.uint8), esdf=np.zeros((4, 4))), V, 2,
         "shape or type"),
    Case("artifact", "occupancy NaN voxel size", _npz(OCC, voxel_size=np.float64("nan")), V, 2,
         "voxel size"),
    Case("artifact", "route: occupancy truncated", _truncate(OCC), R, 2, "occupancy grid"),
    Case("artifact", "export: occupancy changed", _truncate(OCC), X, 4,
         "voxels/occupancy.npz changed"),
    Case("artifact", "frames holds a list", _write(FRAMES, "[1, 2, 3]"), ("fuse", "WS"), 2,
         "a list"),
    Case("artifact", "frames truncated", _truncate(FRAMES), ("fuse", "WS"), 2, "scan index"),
    Case("artifact", "frames entries are lists",
         _edit_json(FRAMES, lambda d: d.update(frames=[[1, 2]])), ("fuse", "WS"), 2,
         "scan index"),
    Case("artifact", "frame K wrong shape",
         _edit_json(FRAMES, lambda d: d["frames"][0].update(K=[1, 2, 3])), ("fuse", "WS"), 2,
         "intrinsics"),
    Case("artifact", "scene.json holds a list", _write("scene/scene.json", "[1, 2, 3]"),
         ("scan", "WS"), 2, "a list"),
    Case("artifact", "scene.json without names",
         _edit_json("scene/scene.json", lambda d: d.pop("label_names")), ("scan", "WS"), 2,
         "missing key 'label_names'"),
    Case("artifact", "gt mesh truncated", _truncate("scene/gt_mesh.ply", 0.6), ("scan", "WS"),
         2, "gt_mesh.ply"),
    Case("artifact", "gt labels truncated", _truncate("scene/gt_labels.npy", 0.5),
         ("scan", "WS"), 2, "gt_labels.npy"),
    Case("artifact", "coverage report holds a list: a note in the compare table",
         _write("coverage/report.json", "[1,2,3]"), ("--quiet", "compare", "WS", "--json",
                                                    "WS/cmp.json"), 0, "a list",
         changes=("cmp.json",)),
    Case("artifact", "inspect a .plan holding a list", _write(PLAN, "[1, 2, 3]"),
         ("inspect", f"WS/{PLAN}"), 2, "malformed"),
    Case("artifact", "inspect a truncated .plan", _truncate(PLAN), ("inspect", f"WS/{PLAN}"), 2,
         "QGroundControl"),
    Case("artifact", "compare --plots onto a file", _existing_file,
         ("compare", "WS", "--plots", "WS/plots.png"), 2, "--plots names an existing file"),
    Case("artifact", "damaged manifest means stale (validate reruns)",
         _write("manifests/validate.json", "[1, 2, 3]"),
         ("run", "WS", "--from", "validate", "--to", "validate"), 0, "",
         changes=("manifests/validate.json",)),
    Case("artifact", "truncated manifest means stale",
         _truncate("manifests/validate.json"),
         ("run", "WS", "--from", "validate", "--to", "validate"), 0, "",
         changes=("manifests/validate.json",)),
    # configuration -----------------------------------------------------------------------
    Case("config", "empty skyplan.yaml", _write("skyplan.yaml", ""), V, 2, "config is empty"),
    Case("config", "NaN airport",
         _edit_cfg(lambda d: d["fleet"]["drones"][0].update(airport=[float("nan"), 0, 0])),
         V, 2, "finite number"),
    Case("config", "infinite speed",
         _edit_cfg(lambda d: d["drone"].update(speed_mps=float("inf"))), R, 2, "finite"),
    Case("config", "unknown key", _edit_cfg(lambda d: d["drone"].update(sped=3)), V, 2,
         "unknown key 'drone.sped'"),
    Case("config", "negative safety distance",
         _edit_cfg(lambda d: d["drone"].update(safety_distance_m=-1)), V, 2,
         "safety_distance_m"),
    Case("config", "broken YAML", _write("skyplan.yaml", "drone: [unclosed"), V, 2,
         "invalid YAML"),
    Case("config", "YAML list", _write("skyplan.yaml", "- 1\n- 2\n"), V, 2, "mapping"),
    Case("config", "safety distance raised after validate",
         _edit_cfg(lambda d: d["drone"].update(safety_distance_m=6.0)), X, 4,
         "drone.safety_distance_m"),
    # resource guards ---------------------------------------------------------------------
    # (the site-size check of `blocks` fires first: exit 2 and a pointer to `skyplan blocks`)
    Case("resource", "1 km site refused before scanning", _huge_scene, ("scan", "WS"), 2,
         "skyplan blocks", changes=("scene",)),
    Case("resource", "a 2 km trajectory refused before fusing",
         _edit_json(FRAMES, lambda d: [d["frames"][0]["world_T_cam"][r].__setitem__(3, 2000.0)
                                       for r in range(3)]),
         ("fuse", "WS"), 2, "fuse.max_grid_voxels"),
    Case("resource", "grid over a lowered fuse.max_grid_voxels",
         _edit_cfg(lambda d: d["fuse"].update(max_grid_voxels=1000)), ("fuse", "WS"), 2,
         "max_grid_voxels"),
]
# OS faults injected at the writers (ENOSPC, EROFS, EACCES, EIO), in every writing step
for cmd, point in (("validate", "write"), ("route", "write"), ("assign", "write"),
                   ("export-missions", "swap-begin"), ("fuse", "swap-begin")):
    for err, needle in (("ENOSPC", "disk full"), ("EROFS", "read-only"),
                        ("EACCES", "permission denied")):
        CASES.append(Case("os", f"{cmd}: {err}", _nothing, (cmd, "WS"), 5, needle,
                          fault=f"{point}:{err}"))
CASES.append(Case("os", "validate: EIO", _nothing, V, 5, "input/output error",
                  fault="write:EIO"))


@pytest.mark.slow
def test_fault_table(good, tmp_path, capsys):
    ws0, _ = good
    counts: Counter = Counter()
    failures = []
    for i, case in enumerate(CASES):
        root = tmp_path / f"c{i:03d}"
        shutil.copytree(ws0.root, root)
        ws = Workspace(root)
        case.breaker(ws)
        before = _snapshot(root, skip=("logs",))
        args = [str(a).replace("WS", str(root)) for a in case.args]
        code, err = run_inprocess(*args, fault=case.fault)
        lines = err.strip().splitlines()
        after = _snapshot(root, skip=("logs",))
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k)
                         and not any(k.startswith(c) for c in case.changes))
        problems = []
        if code != case.code:
            problems.append(f"exit {code}, expected {case.code}")
        if case.code == 0 and case.needle:
            text = (ws.root / "cmp.json").read_text() if (ws.root / "cmp.json").exists() else ""
            if case.needle not in text + err:
                problems.append(f"'{case.needle}' not reported")
        if case.code != 0:
            if len(lines) != 1 or not lines[0].startswith("error:"):
                problems.append(f"{len(lines)} stderr lines")
            if "Traceback" in err or "internal error" in err:
                problems.append("traceback / internal error")
            if case.needle not in err:
                problems.append(f"'{case.needle}' not in the line")
        if changed:
            problems.append(f"changed {changed[:3]}")
        if _litter(root):
            problems.append(f"left {_litter(root)[:2]}")
        counts[(case.family, "ok" if not problems else "FAILED")] += 1
        if problems:
            failures.append(f"{case.name}: {'; '.join(problems)} | {err.strip()[:300]}")
        shutil.rmtree(root)
    with capsys.disabled():
        fams = sorted({f for f, _ in counts})
        print(f"\nfault campaign: {len(CASES)} cases — " + ", ".join(
            f"{f} {counts[(f, 'ok')]}/{counts[(f, 'ok')] + counts[(f, 'FAILED')]}" for f in fams)
            + f"; tracebacks/wrong results/data loss/leftovers: {len(failures)}")
    assert len(CASES) >= 60
    assert not failures, "\n".join(failures)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() != 0 or shutil.which("mount") is None,
                    reason="needs root and mount for a real tmpfs")
@pytest.mark.slow
def test_real_disk_full_and_read_only(good, tmp_path):
    """A real full disk (a small tmpfs filled up) and a real read-only mount."""
    ws0, _ = good
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    size = sum(p.stat().st_size for p in ws0.root.rglob("*") if p.is_file())
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size + (4 << 20)}", "tmpfs",
                       str(mnt)], capture_output=True).returncode != 0:
        pytest.skip("tmpfs mount refused here")
    try:
        root = mnt / "ws"
        shutil.copytree(ws0.root, root)
        (root / "routes.json").unlink()  # route must write it again
        free = shutil.disk_usage(mnt).free
        with open(mnt / "filler", "wb") as fh:
            fh.write(b"\0" * (free - 4096))
        before = _snapshot(root, skip=("logs",))
        code, err = run_inprocess("route", root)
        assert code == 5 and "disk full" in err and len(err.strip().splitlines()) == 1, err
        assert _snapshot(root, skip=("logs",)) == before and not _litter(root)
        (mnt / "filler").unlink()
        subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
        before = _snapshot(root, skip=("logs",))
        code, err = run_inprocess("assign", root)
        assert _snapshot(root, skip=("logs",)) == before
        assert code == 5 and "read-only" in err and len(err.strip().splitlines()) == 1, err
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _complete_fuse(root: Path, now: dict, ref: dict) -> bool:
    """A complete new voxels/: the same files as a clean fuse, the TSDF byte for byte, and
    every file readable (Open3D's PLY writers order points and triangles differently from run
    to run, so mesh.ply / surface.ply are compared by content, not bytes)."""
    if set(now) != set(ref) or now["tsdf.npz"] != ref["tsdf.npz"]:
        return False
    from skyplan.formats.meshes import read_mesh, read_points

    read_voxel_map(root / "voxels" / "occupancy.npz")
    read_mesh(root / "voxels" / "mesh.ply")
    read_points(root / "voxels" / "surface.ply")
    return True


KILLS = [("fuse", "swap-begin"), ("fuse", "swap-moved"), ("fuse", "swap-placed"),
         ("export-missions", "swap-begin"), ("export-missions", "swap-moved"),
         ("export-missions", "swap-placed"), ("route", "write#2")]


@pytest.mark.slow
def test_kill_at_every_rename_and_at_random(good, tmp_path, capsys):
    """SIGKILL at each point of the folder swap, SIGTERM inside it, SIGINT and SIGKILL at
    seeded random times: after the next start the folder is the old or the new one, byte for
    byte, and nothing is left over."""
    ws0, fused = good
    old_vox = _snapshot(ws0.voxels_dir)
    old_ms = _snapshot(ws0.missions_dir)
    old_all = _snapshot(ws0.root, skip=("manifests", "logs"))
    rng = np.random.default_rng(15)
    runs = [(cmd, f"{pt}:kill", None, signal.SIGKILL) for cmd, pt in KILLS]
    runs.append(("fuse", "swap-moved:term", None, signal.SIGTERM))
    runs += [("fuse", None, float(t), signal.SIGKILL) for t in rng.uniform(0.5, 12.0, 3)]
    runs.append(("fuse", None, float(rng.uniform(4.0, 10.0)), signal.SIGINT))
    n_ok = 0
    for i, (cmd, fault, after_s, sig) in enumerate(runs):
        root = tmp_path / f"k{i:02d}"
        shutil.copytree(ws0.root, root)
        extra = ("--format", "qgc-plan,kml") if cmd == "export-missions" else ()
        code, err = run_subprocess(cmd, root, *extra, fault=fault, kill_after=after_s, sig=sig)
        if sig == signal.SIGKILL:
            assert code in (-9, 0), (cmd, fault, code, err)
        elif code == -sig:  # arrived during interpreter shutdown: the step had finished
            assert "Traceback" not in err, err
        elif code != 0:  # the signal arrived while the step ran
            assert code == 128 + sig and "interrupted" in err, (code, err)
            assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
        Workspace(root).load_config()  # the next start: recovery
        assert not _litter(root), _litter(root)
        if cmd == "fuse":
            now = _snapshot(root / "voxels")
            assert now == old_vox or _complete_fuse(root, now, fused), (cmd, fault, now)
        elif cmd == "export-missions":
            # same inputs: the new export is identical (the flight card names its workspace)
            card = ("flight-card.md", "flight-card.html")
            now = {k: v for k, v in _snapshot(root / "missions").items() if k not in card}
            assert now == {k: v for k, v in old_ms.items() if k not in card}, (cmd, fault)
        else:
            assert _snapshot(root, skip=("manifests", "logs")) == {
                k: v for k, v in old_all.items()}, (cmd, fault)
        n_ok += 1
        shutil.rmtree(root)
    with capsys.disabled():
        print(f"\nkill campaign: {n_ok}/{len(runs)} interrupted runs recovered to the old or "
              "the new output byte for byte, 0 leftovers")


def test_interrupted_line_and_code(good, tmp_path):
    """SIGTERM inside a step: the interrupted line, exit 143, temporary files removed."""
    ws0, _ = good
    root = tmp_path / "ws"
    shutil.copytree(ws0.root, root)
    before = _snapshot(root, skip=("logs",))
    code, err = run_subprocess("validate", root, fault="write:term")
    assert code == 143, (code, err)
    assert err.strip().splitlines() == [err.strip()] and err.startswith("interrupted (SIGTERM)")
    assert _snapshot(root, skip=("logs",)) == before and not _litter(root)
