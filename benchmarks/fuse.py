"""Benchmark of `skyplan fuse`'s TSDF integration against a bare Open3D integrate loop.

Scans a built-in scene with `skyplan scan` (or reuses ``--ws``), loads the depth frames into
memory, then times, over the same frames and in the same run, for each voxel size:

- ``bare``: Open3D's own loop, ``compute_unique_block_coordinates`` + ``integrate`` (unit
  weights) — the reference;
- ``weighted``: skyplan's loop — incidence cosines and stereo weights per pixel, then the
  weighted kernel of :class:`skyplan.geometry.tsdf.WeightedTSDF` (what `skyplan fuse` runs);
- ``builtin_reweight``: the rejected alternative — Open3D's integrate, then a second pass that
  projects the same voxels again to reshape their weight increment (its TSDF values stay the
  unit-weight average, so it is also wrong, not only slower).

Reports frames/s, voxel visits/s (voxels of the blocks each frame touches), peak RSS of each
loop, the ratio weighted/bare, and the accuracy of the weighted and unit-weight meshes
against the ground truth, and the 1-minute load average before and after each figure.
Optionally (``--full``) the whole `fuse` step over all the scan's frames, against a bare
Open3D integration of all those frames (read from disk as the step reads them). Writes
``benchmarks/results/fuse.json``.

    python benchmarks/fuse.py [--scene pavilion] [--frames 400] [--voxels 0.1 0.05]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "2")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402
import open3d.core as o3c  # noqa: E402

from skyplan.formats.scan import read_scan  # noqa: E402
from skyplan.geometry.tsdf import WeightedTSDF, incidence_cosine, observation_weights  # noqa: E402
from skyplan.steps import fuse as fuse_step  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402


def rss_reset() -> None:
    """Reset the kernel's peak-RSS mark (Linux); harmless elsewhere."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def rss_peak_mib() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def rss_now_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def loadavg() -> float:
    """The 1-minute load average (Linux); nan elsewhere."""
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return float("nan")


# initial block capacity of the timed grids: none of them grows (Open3D's own growth copies
# block by block, ~0.3 ms per block, and would dominate the bare loop at 0.05 m)
CAPACITY = 100_000


def load_frames(ws: Workspace, n: int | None, dmax: float):
    scan = read_scan(ws.scan_dir)
    frames = []
    for f in scan.frames:
        d = scan.load_depth(f)
        d = np.where(d <= dmax, d, np.float32(0.0))
        if (d > 0).any():
            frames.append((d, f.K, f.world_T_cam))
    if n:
        step = max(1, len(frames) // n)
        frames = frames[::step][:n]
    return scan, frames


def loop_bare(frames, vs, trunc_vox, res, dmax):
    vbg = o3d.t.geometry.VoxelBlockGrid(["tsdf", "weight"], [o3c.float32, o3c.float32],
                                        [[1], [1]], vs, res, CAPACITY, o3c.Device("CPU:0"))
    visits = 0
    t0 = time.perf_counter()
    for d, K, T in frames:
        img = o3d.t.geometry.Image(o3c.Tensor(d))
        Kt = o3c.Tensor(K)
        Et = o3c.Tensor(np.linalg.inv(T))
        blocks = vbg.compute_unique_block_coordinates(img, Kt, Et, 1.0, dmax, trunc_vox)
        vbg.integrate(blocks, img, Kt, Et, 1.0, dmax, trunc_vox)
        visits += blocks.shape[0]
    return time.perf_counter() - t0, visits * res ** 3, vbg


def loop_weighted(frames, vs, trunc_vox, res, dmax, cfg, weighted=True):
    fu = cfg.fuse
    t = WeightedTSDF(vs, trunc_vox, res, CAPACITY, dmax)
    k = fuse_step.sigma_per_z2(cfg)
    t0 = time.perf_counter()
    for d, K, T in frames:
        w = None
        if weighted:
            cos = incidence_cosine(d, K, fu.normal_window_px)
            w = observation_weights(d, K, sigma_per_z2=k, noise_floor_m=fu.noise_floor_voxels * vs,
                                    min_incidence=fu.min_incidence_weight, cos=cos)
        t.integrate(d, K, T, w)
    return time.perf_counter() - t0, t


def loop_builtin_reweight(frames, vs, trunc_vox, res, dmax, cfg):
    """Open3D integrate, then re-project the frame's voxels to reshape the weight increment."""
    fu = cfg.fuse
    t = WeightedTSDF(vs, trunc_vox, res, CAPACITY, dmax)
    k = fuse_step.sigma_per_z2(cfg)
    t0 = time.perf_counter()
    for d, K, T in frames:
        cos = incidence_cosine(d, K, fu.normal_window_px)
        w = observation_weights(d, K, sigma_per_z2=k, noise_floor_m=fu.noise_floor_voxels * vs,
                                min_incidence=fu.min_incidence_weight, cos=cos)
        img, Kt, Et, blocks = t._blocks(d, K, np.linalg.inv(T))
        t.vbg.integrate(blocks, img, Kt, Et, 1.0, dmax, trunc_vox)
        # second pass: same projection as the weighted kernel, weight += w - 1
        buf, _ = t.vbg.hashmap().find(blocks)
        wsum = t.vbg.attribute("weight").numpy().reshape(-1)
        keys = blocks.numpy().astype(np.float32)
        P = (K @ np.linalg.inv(T)[:3]).astype(np.float32)
        borig = (keys * np.float32(res * vs)) @ P[:, :3].T + P[:, 3]
        loc = t._local @ P[:, :3].T
        z = (borig[:, 2:3] + loc[None, :, 2]).ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.rint((borig[:, 0:1] + loc[None, :, 0]).ravel() / z)
            v = np.rint((borig[:, 1:2] + loc[None, :, 1]).ravel() / z)
        h, wd = d.shape
        lin = (np.clip(v, -1, h).astype(np.int32) + 1) * (wd + 2) + np.clip(u, -1, wd).astype(
            np.int32) + 1
        dp = np.pad(d, 1).ravel()[lin]
        sel = np.flatnonzero((dp - z >= -t.trunc) & (dp > 0) & (z > 0))
        r3 = res ** 3
        flat = buf.numpy().astype(np.int64)[sel // r3] * r3 + sel % r3
        wsum[flat] += np.pad(w, 1).ravel()[lin[sel]] - 1.0
    return time.perf_counter() - t0


def full_step(ws: Workspace, cfg, tv: float, res: int, dmax: float) -> dict:
    """The whole `fuse` step against a bare Open3D integration of all its frames (the frames
    read from disk as the step reads them, then integrated with unit weights)."""
    vs = cfg.planning.voxel_size_m
    load0 = loadavg()
    t0 = time.perf_counter()
    scan = read_scan(ws.scan_dir)
    frames = []
    for f in scan.frames:
        d = scan.load_depth(f)
        frames.append((np.where(d <= dmax, d, np.float32(0.0)), f.K, f.world_T_cam))
    t_read = time.perf_counter() - t0
    frames = [fr for fr in frames if (fr[0] > 0).any()]  # Open3D refuses empty frames
    c0 = time.process_time()
    t_bare, _, vbg = loop_bare(frames, vs, tv, res, dmax)
    c_bare = time.process_time() - c0
    grew = vbg.hashmap().capacity() != CAPACITY
    del vbg, frames
    load1 = loadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    r = fuse_step.run(ws, cfg, progress=False)
    t_step, c_step = time.perf_counter() - t0, time.process_time() - c0
    load2 = loadavg()
    return {"seconds": round(t_step, 2), "cpu_s": round(c_step, 2), "all_frames": r.frames,
            "timings_s": r.timings_s, "grid_shape": r.grid_shape,
            "bare_all_frames_s": round(t_bare, 2), "bare_all_frames_cpu_s": round(c_bare, 2),
            "ratio_cpu_step_vs_bare": round(c_step / c_bare, 2),
            "read_all_frames_s": round(t_read, 2), "bare_grid_grew": grew,
            "ratio_step_vs_bare": round(t_step / t_bare, 2),
            "ratio_step_vs_read_and_bare": round(t_step / (t_read + t_bare), 2),
            "load_before_bare": load0, "load_before_step": load1, "load_after_step": load2,
            # the outputs' SHA-256 (first 16 hex digits): runs of two trees compare byte for byte
            "outputs_sha256": {p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:16]
                               for p in sorted(ws.voxels_dir.iterdir())}}


def _commit() -> str:
    """The worktree's commit (and '+dirty' with uncommitted changes), or '' outside git."""
    import subprocess

    try:
        c = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                           capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=True).stdout.strip()
        return c + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return ""


def _full_at(ws: Workspace, cfg, vs: float, tv: float, res: int, dmax: float) -> dict:
    c = cfg.model_copy(deep=True)
    c.planning.voxel_size_m = vs
    return full_step(ws, c, tv, res, dmax)


def _print_full(fs: dict) -> None:
    print(f"  whole step {fs['seconds']:.1f} s (CPU {fs['cpu_s']:.1f} s) "
          f"{fs['timings_s']} vs bare integration of all {fs['all_frames']} frames "
          f"{fs['bare_all_frames_s']:.1f} s (CPU {fs['bare_all_frames_cpu_s']:.1f} s; "
          f"+ reading {fs['read_all_frames_s']:.1f} s): {fs['ratio_step_vs_bare']:.2f}x "
          f"wall, {fs['ratio_cpu_step_vs_bare']:.2f}x CPU "
          f"({fs['ratio_step_vs_read_and_bare']:.2f}x with reading); load "
          f"{fs['load_before_bare']:.2f} / {fs['load_before_step']:.2f} / "
          f"{fs['load_after_step']:.2f}", flush=True)


def mesh_accuracy(mesh: o3d.geometry.TriangleMesh, gt_path: Path) -> dict:
    if not gt_path.exists() or len(mesh.triangles) == 0:
        return {}
    gt = o3d.io.read_triangle_mesh(str(gt_path))
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(gt))
    o3d.utility.random.seed(0)
    pts = np.asarray(mesh.sample_points_uniformly(100_000).points, np.float32)
    d = sc.compute_distance(o3c.Tensor(pts)).numpy()
    return {"mesh_to_gt_mean_m": round(float(d.mean()), 4),
            "mesh_to_gt_p90_m": round(float(np.percentile(d, 90)), 4)}


def interleaved(fns: dict, repeat: int) -> dict:
    """Run each loop ``repeat`` times, alternating between them (so a burst of load on the
    shared machine hits all alike); keep each loop's fastest run and its peak RSS growth."""
    best: dict = {}
    for _ in range(repeat):
        for name, fn in fns.items():
            rss_reset()
            base = rss_now_mib()
            c0 = time.process_time()
            r = fn()
            cpu = time.process_time() - c0
            peak = rss_peak_mib()
            if name not in best or r[0] < best[name][0]:
                best[name] = (r[0], r, peak, peak - base, cpu)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="pavilion")
    ap.add_argument("--ws", type=Path, help="reuse a scanned workspace")
    ap.add_argument("--frames", type=int, default=400, help="frames used (evenly subsampled)")
    ap.add_argument("--voxels", type=float, nargs="+", default=[0.1, 0.05])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--full", action="store_true", help="also time the whole fuse step")
    ap.add_argument("--step-only", action="store_true",
                    help="only the whole step against the bare integration (implies --full)")
    ap.add_argument("--capacity", type=int, default=CAPACITY,
                    help="initial block capacity of the timed grids (large enough not to grow)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "fuse.json")
    args = ap.parse_args()
    globals()["CAPACITY"] = args.capacity

    tmp = None
    if args.ws is None:
        from skyplan.steps import init as init_step
        from skyplan.steps import scan as scan_step

        tmp = Path(tempfile.mkdtemp(prefix="skyplan-bench-fuse-"))
        ws = Workspace(tmp / "ws")
        init_step.run(ws.root, scene=args.scene)
        t0 = time.perf_counter()
        scan_step.run(ws)
        print(f"scanned {args.scene} in {time.perf_counter() - t0:.1f} s")
    else:
        ws = Workspace(args.ws)
    cfg = ws.load_config()
    scan = read_scan(ws.scan_dir)
    dmax = fuse_step.depth_limit(cfg, scan)
    scan, frames = load_frames(ws, args.frames, dmax)
    res = cfg.fuse.block_resolution
    tv = cfg.planning.truncation_voxels
    h, w = frames[0][0].shape
    result = {
        "benchmark": "fuse",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "commit": _commit(),
        "open3d": o3d.__version__,
        "scene": args.scene if args.ws is None else str(args.ws),
        "frames": len(frames), "frame_size": [w, h], "truncation_voxels": tv,
        "block_resolution": res, "repeat": args.repeat, "block_capacity": args.capacity,
        "runs": [],
    }
    for vs in args.voxels:
        n = len(frames)
        if args.step_only:
            run = {"voxel_size_m": vs, "full_step": _full_at(ws, cfg, vs, tv, res, dmax)}
            result["runs"].append(run)
            _print_full(run["full_step"])
            continue

        def bare(vs=vs):
            dt, visits, _ = loop_bare(frames, vs, tv, res, dmax)  # grid freed on return
            return dt, visits

        def weighted(vs=vs):
            dt, t = loop_weighted(frames, vs, tv, res, dmax, cfg)
            return dt, t.n_blocks

        def reweight(vs=vs):
            return (loop_builtin_reweight(frames, vs, tv, res, dmax, cfg),)

        load0 = loadavg()
        best = interleaved({"bare": bare, "weighted": weighted, "reweight": reweight},
                           args.repeat)
        load1 = loadavg()
        bt, (_, visits), bpeak, bgrow, bcpu = best["bare"]
        wt, (_, blocks), wpeak, wgrow, wcpu = best["weighted"]
        rt, _, rpeak, rgrow, rcpu = best["reweight"]
        # quality (untimed): weighted mesh at fuse.weight_threshold, unit-weight mesh at
        # Open3D's default threshold of 3 observations
        _, tsdf = loop_weighted(frames, vs, tv, res, dmax, cfg)
        acc_w = mesh_accuracy(tsdf.mesh(cfg.fuse.weight_threshold), ws.gt_mesh)
        del tsdf
        _, _, vbg = loop_bare(frames, vs, tv, res, dmax)
        acc_u = mesh_accuracy(vbg.extract_triangle_mesh(3.0).to_legacy(), ws.gt_mesh)
        del vbg

        def entry(dt, peak, grow, cpu, n=n, visits=visits):
            return {"seconds": round(dt, 3), "cpu_s": round(cpu, 3),
                    "frames_per_s": round(n / dt, 1),
                    "voxels_per_s": round(visits / dt), "peak_rss_mib": round(peak, 1),
                    "rss_growth_mib": round(grow, 1)}

        run = {
            "voxel_size_m": vs, "load_before": load0, "load_after": load1,
            "tsdf_blocks": blocks,
            "voxel_visits_per_frame": round(visits / n),
            "bare": entry(bt, bpeak, bgrow, bcpu), "weighted": entry(wt, wpeak, wgrow, wcpu),
            "builtin_reweight": entry(rt, rpeak, rgrow, rcpu),
            "ratio_weighted_vs_bare": round(bt / wt, 3),
            "ratio_builtin_reweight_vs_bare": round(bt / rt, 3),
            "accuracy_weighted": acc_w, "accuracy_unit_weight": acc_u,
        }
        if args.full:
            run["full_step"] = _full_at(ws, cfg, vs, tv, res, dmax)
        result["runs"].append(run)
        print(f"voxel {vs:g} m, {n} frames {w}x{h}: bare {n / bt:.1f} fr/s, weighted "
              f"{n / wt:.1f} fr/s (ratio {bt / wt:.2f}), built-in+reweight {n / rt:.1f} fr/s "
              f"(ratio {bt / rt:.2f}); CPU bare {bcpu:.2f} s, weighted {wcpu:.2f} s; "
              f"{visits / bt / 1e6:.1f} vs {visits / wt / 1e6:.1f} M "
              f"voxels/s; RSS growth {bgrow:.0f} / {wgrow:.0f} MiB; accuracy weighted "
              f"{acc_w}, unit {acc_u}; load {load0:.2f} -> {load1:.2f}", flush=True)
        if args.full:
            _print_full(run["full_step"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
