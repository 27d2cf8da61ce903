"""`skyplan fuse`: depth frames -> weighted TSDF, surface, mesh and planning occupancy grid.

Reads ``WS/scan/`` and writes, all at once (a failure leaves the previous ``WS/voxels/``):

- ``tsdf.npz``: the Open3D ``VoxelBlockGrid`` (``tsdf``, ``weight``), ``VoxelBlockGrid.load``;
- ``surface.ply``: zero-crossing points with outward unit normals (TSDF gradient);
- ``mesh.ply``: marching-cubes triangle mesh of the surface;
- ``occupancy.npz``: free / occupied / unknown grid with its ESDF (``formats/voxels.py``).
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy import ndimage

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError, ResourceError
from skyplan.formats.scan import ScanSet, read_scan
from skyplan.formats.voxels import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    VoxelMap,
    esdf_from_state,
    write_voxel_map,
)
from skyplan.geometry import stereo
from skyplan.geometry.jit import nb
from skyplan.geometry.occupancy import OccupancyGrid, ray_set
from skyplan.geometry.tsdf import (
    WeightedTSDF,
    default_threads,
    incidence_cosine,
    numba_threads,
    observation_weights,
)
from skyplan.pipeline import record
from skyplan.resources import check_disk, check_grid, grid_voxels
from skyplan.sites import check_one_workspace
from skyplan.ui import track
from skyplan.workspace import Workspace, atomic_dir


@dataclass
class FuseResult:
    frames: int
    valid_pixels: int
    tsdf_blocks: int
    tsdf_voxels: int
    surface_points: int
    mesh_triangles: int
    surface_area_m2: float
    bounds_min: list[float]
    bounds_max: list[float]
    grid_shape: list[int]
    unknown_fraction: float
    free_fraction: float
    occupied_fraction: float
    timings_s: dict[str, float] = field(default_factory=dict)
    outputs: list[Path] = field(default_factory=list)


MIN_CARVE_COS = 0.05  # grazing limit of the carving margin (margin / cos <= 20 margins)
CARVE_BATCH_RAYS = 1 << 16  # rays per batch of frames (cache-sized arrays)


@dataclass
class _CarveFrame:
    """What carving needs of a frame: its pose, intrinsics and subsampled depth."""

    T: np.ndarray
    K: np.ndarray
    u: np.ndarray
    v: np.ndarray
    depth: np.ndarray  # (n,) z-depth of subsampled pixels; 0 = no return, -1 = dropout
    cos: np.ndarray  # (n,) incidence cosine at those pixels (0 where unknown)
    marked: bool = True  # no-returns marked by the scan (else 0 pixels taken as no-return)


def depth_limit(cfg: SkyplanConfig, scan: ScanSet) -> float:
    """Farthest depth used: the scanner's max range, or the scan's own, whichever is nearer."""
    return float(min(cfg.scanner.max_range_m, scan.max_depth_m))


def surface_range(cfg: SkyplanConfig, dmax: float) -> float:
    """Farthest depth fused into the surface: ``fuse.surface_range_m``, default the depth limit
    (never beyond it)."""
    sr = cfg.fuse.surface_range_m
    return float(dmax if sr is None else min(dmax, sr))


def no_return_range(cfg: SkyplanConfig, dmax: float) -> float:
    """How far a no-return ray carves: ``fuse.no_return_carve_m``, default the depth limit."""
    nr = cfg.fuse.no_return_carve_m
    return float(dmax if nr is None else nr)


def sigma_per_z2(cfg: SkyplanConfig) -> float:
    """Stereo noise model sigma_z = k z^2 with k = sigma_d / (f b) of the scanner rig."""
    return float(stereo.depth_sigma(1.0, cfg.scanner))


READ_AHEAD = 8  # frames decoded ahead by the reader thread


def _read_frames(scan: ScanSet, frames):
    """(frame, (depth, no-return mask)) of every frame, in order. With more than one thread
    (``default_threads``) a reader thread decodes the next :data:`READ_AHEAD` frames while
    the caller integrates (zlib and file reads release the GIL); a read error is raised
    when its frame is reached."""
    if default_threads() < 2:
        for f in frames:
            yield f, scan.load_depth_and_no_return(f)
        return
    it = iter(frames)
    with ThreadPoolExecutor(1, thread_name_prefix="fuse-read") as ex:
        ahead: deque = deque()
        for f in it:
            ahead.append((f, ex.submit(scan.load_depth_and_no_return, f)))
            if len(ahead) >= READ_AHEAD:
                break
        while ahead:
            f, fut = ahead.popleft()
            nxt = next(it, None)
            if nxt is not None:
                ahead.append((nxt, ex.submit(scan.load_depth_and_no_return, nxt)))
            yield f, fut.result()


def integrate_frames(cfg: SkyplanConfig, scan: ScanSet, keep_carving: bool = True,
                     progress: bool = True) -> tuple[WeightedTSDF, list[_CarveFrame], dict]:
    """Fuse every frame of ``scan``; returns the TSDF, carving rays and pixel statistics."""
    pl, fu = cfg.planning, cfg.fuse
    dmax = depth_limit(cfg, scan)
    srange = surface_range(cfg, dmax)
    tsdf = WeightedTSDF(pl.voxel_size_m, pl.truncation_voxels, fu.block_resolution,
                        fu.block_count, dmax)
    stats = {"valid": 0, "beyond": 0, "max_depth": 0.0, "frames_with_depth": 0}
    carve: list[_CarveFrame] = []
    s = fu.carve_stride_px
    frames = track(scan.frames, "fusing frames") if progress else scan.frames
    explicit = scan.no_return_value is not None
    pixels: dict[tuple[int, int], tuple] = {}
    for f, (depth, no_return) in _read_frames(scan, frames):
        pos = depth > 0
        valid = pos & (depth <= dmax)
        nvalid = int(np.count_nonzero(valid))
        stats["valid"] += nvalid
        stats["beyond"] += int(np.count_nonzero(pos)) - nvalid
        if pos.any():
            stats["max_depth"] = max(stats["max_depth"], float(depth.max()))
        stats["frames_with_depth"] += nvalid > 0
        cos = None
        if nvalid:
            d = np.where(valid, depth, np.float32(0.0))
            cos = incidence_cosine(d, f.K, fu.normal_window_px)
            # the surface from depths within the surface range; all of them carve below
            d = np.where(d <= srange, d, np.float32(0.0))
            w = None
            if fu.weighting == "stereo":
                w = observation_weights(
                    d, f.K, sigma_per_z2=sigma_per_z2(cfg),
                    noise_floor_m=fu.noise_floor_voxels * pl.voxel_size_m,
                    min_incidence=fu.min_incidence_weight, cos=cos)
            if (d > 0).any():
                tsdf.integrate(d, f.K, f.world_T_cam, w)
        if keep_carving:
            if (f.height, f.width) not in pixels:  # one pixel grid per frame size, shared
                vv, uu = np.meshgrid(np.arange(s // 2, f.height, s),
                                     np.arange(s // 2, f.width, s), indexing="ij")
                pixels[f.height, f.width] = vv, uu, uu.ravel(), vv.ravel()
            vv, uu, u_flat, v_flat = pixels[f.height, f.width]
            sub = depth[vv, uu]
            if explicit:  # the scan marks no-return pixels; any other 0 is no information
                sub = np.where((sub == 0) & ~no_return[vv, uu], np.float32(-1.0), sub)
            elif fu.zero_is_no_return:
                # a 0 pixel next to measured depth is a dropout, not a ray into empty space
                k = 2 * fu.no_return_erode_px + 1
                empty = ndimage.maximum_filter(depth, size=k, mode="nearest") == 0
                sub = np.where((sub == 0) & ~empty[vv, uu], np.float32(-1.0), sub)
            else:
                sub = np.where(sub == 0, np.float32(-1.0), sub)
            sub_cos = cos[vv, uu] if cos is not None else np.zeros(sub.shape, np.float32)
            carve.append(_CarveFrame(T=f.world_T_cam, K=f.K, u=u_flat, v=v_flat,
                                     depth=sub.ravel(), cos=sub_cos.ravel(),
                                     marked=explicit))
    return tsdf, carve, stats


def _check_pixels(stats: dict, scan: ScanSet, dmax: float) -> None:
    where = str(scan.root / "frames.json")
    n = len(scan.frames)
    if stats["valid"] > 0:
        return
    if stats["beyond"] > 0:
        raise InputError(
            f"every depth of all {n} frames is beyond the {dmax:g} m range (largest "
            f"{stats['max_depth']:.1f} m)", where,
            f"check depth_scale ({scan.depth_scale:g} stored units per metre) or the range")
    raise InputError(f"no frame has a valid depth pixel (all {n} frames are empty)", where,
                     "check the depth images or rerun the scan")


def _batches(carve: list[_CarveFrame]):
    """Runs of consecutive frames sharing one pixel set, ~CARVE_BATCH_RAYS rays each."""
    i = 0
    while i < len(carve):
        j = i + 1
        while (j < len(carve) and carve[j].u is carve[i].u and carve[j].v is carve[i].v
               and (j - i + 1) * len(carve[i].u) <= CARVE_BATCH_RAYS):
            j += 1
        yield carve[i:j]
        i = j


def _spans(cfg: SkyplanConfig, batch: list[_CarveFrame], dmax: float) -> dict:
    """Carve spans (metres along each ray) of a batch of frames with one pixel set, as
    (frames, rays) arrays: origins, unit world directions, t0, t1, hit mask, ray ends."""
    fu, sc = cfg.fuse, cfg.scanner
    margin = fu.surface_margin_voxels * cfg.planning.occupancy_voxel_m
    nr = no_return_range(cfg, dmax)
    K = np.stack([cf.K for cf in batch])[:, :, :, None]
    T = np.stack([cf.T for cf in batch])
    u, v = batch[0].u, batch[0].v
    dc = np.stack([(u + 0.5 - K[:, 0, 2]) / K[:, 0, 0], (v + 0.5 - K[:, 1, 2]) / K[:, 1, 1],
                   np.ones((len(batch), len(u)))], axis=2)
    scale = np.linalg.norm(dc, axis=2)  # the length of the pixel ray per unit z
    dw = (dc / scale[..., None]) @ T[:, :3, :3].transpose(0, 2, 1)
    o = T[:, None, :3, 3]
    d = np.stack([cf.depth for cf in batch]).astype(float)
    hit = (d > 0) & (d <= dmax)
    sig = sigma_per_z2(cfg) * d * d
    t_hit = d * scale
    # stop where the sample's distance to the hit's tangent plane, (t_hit - t) cos, drops
    # under the margin: at grazing incidence that is far before the hit
    cos = np.maximum(np.stack([cf.cos for cf in batch]).astype(float), MIN_CARVE_COS)
    t1 = np.where(hit, t_hit - margin / cos - fu.carve_sigma * sig * scale, 0.0)
    t0 = np.zeros_like(t1)
    # no return (0) or beyond range: carve up to the no-return range (never past the depth)
    nret = ~hit & (d >= 0)
    t1_nr = np.where(d > dmax, np.minimum(nr, t_hit - margin), nr)
    t1 = np.where(nret, t1_nr, t1)
    # a marked no-return saw nothing from the lens on; a guessed one (a 0 pixel) may hide
    # something closer than the minimum range
    marked = np.array([cf.marked for cf in batch])[:, None]
    t0 = np.where(nret, np.where(marked, 0.0, sc.min_range_m), t0)
    ends = o + dw * np.where(hit, t_hit, np.maximum(t1, 0.0))[..., None]
    return {"o": o, "dw": dw, "t0": t0, "t1": t1, "hit": hit, "d": d, "ends": ends}


def _ray_sets(cfg: SkyplanConfig, carve: list[_CarveFrame], dmax: float, vs: float,
               step: float) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """One pass over the frames in batches: the carving rays of each batch as
    :func:`~skyplan.geometry.occupancy.ray_set` makes them (they do not depend on where the
    grid lies), split into rays with a return and no-return rays, the far hits, and the
    bounds of every origin and ray end. A ray set is (origins (F, 3), each ray's origin row,
    directions, first and last samples): ~24 bytes a ray."""
    srange = surface_range(cfg, dmax)
    sets: list[tuple[bool, tuple]] = []
    far: list[np.ndarray] = []
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for batch in _batches(carve):
        sp = _spans(cfg, batch, dmax)
        ends, o = sp["ends"], sp["o"][:, 0]
        far.append(ends[sp["hit"] & (sp["d"] > srange)])
        lo = np.minimum(lo, np.minimum(ends.min(axis=(0, 1)), o.min(axis=0)))
        hi = np.maximum(hi, np.maximum(ends.max(axis=(0, 1)), o.max(axis=0)))
        rows = np.repeat(np.arange(len(batch), dtype=np.int32), sp["hit"].shape[1])
        hit = sp["hit"].ravel()
        dw, t0, t1 = sp["dw"].reshape(-1, 3), sp["t0"].ravel(), sp["t1"].ravel()
        for no_return, sel in ((False, hit), (True, ~hit)):
            keep, dv, i0, i1 = ray_set(dw[sel], t0[sel], t1[sel], step, vs)
            if len(dv):
                sets.append((no_return, (o, rows[sel][keep], dv, i0, i1)))
    return sets, np.concatenate(far) if far else np.zeros((0, 3)), lo, hi


def build_occupancy(cfg: SkyplanConfig, carve: list[_CarveFrame], surface_pts: np.ndarray,
                    dmax: float, weak_pts: np.ndarray | None = None,
                    mesh: tuple[np.ndarray, np.ndarray] | None = None) -> OccupancyGrid:
    """Occupied from the fused surface (points, and the triangles of ``mesh`` = (vertices,
    triangles) sampled at half a voxel), free from carving rays, the rest unknown.

    The carving rays are made once (:func:`_ray_sets`: the grid's bounds come from their
    ends), the grid is marked, then every ray set is carved.
    """
    pl, fu = cfg.planning, cfg.fuse
    nr = no_return_range(cfg, dmax)
    step = fu.carve_step_voxels * pl.occupancy_voxel_m
    # hits beyond the surface range are not fused, but something is there: weak obstacles
    sets, far_pts, lo, hi = _ray_sets(cfg, carve, dmax, pl.occupancy_voxel_m, step)
    # (a triangle's samples lie in the box of its vertices)
    for pts in [surface_pts] + ([mesh[0]] if mesh is not None else []):
        if len(pts):
            lo = np.minimum(lo, pts.min(axis=0))
            hi = np.maximum(hi, pts.max(axis=0))
    grid = OccupancyGrid(lo, hi, pl.occupancy_voxel_m, fu.border_voxels)
    if grid.size > fu.max_grid_voxels:
        raise ResourceError(
            f"occupancy grid of {grid.shape} voxels exceeds fuse.max_grid_voxels "
            f"({fu.max_grid_voxels})", "config planning.occupancy_voxel_m",
            "use a coarser planning.occupancy_voxel_m, a shorter fuse.no_return_carve_m, "
            "raise fuse.max_grid_voxels, or split the site with `skyplan blocks`")
    tol = fu.occupied_margin_voxels * pl.voxel_size_m
    grid.mark_occupied(surface_pts, margin=tol)
    if mesh is not None:
        grid.mark_mesh(*mesh, 0.5 * pl.occupancy_voxel_m, margin=tol)
    weak_pts = far_pts if weak_pts is None else np.concatenate([weak_pts, far_pts])
    if len(weak_pts):
        grid.mark_occupied(weak_pts, weak=True, margin=tol)
    grid.prepare()
    # each ray set one compiled call parallel over its rays (rays only ever set free bits:
    # the result does not depend on the order or the threads)
    nb.set_num_threads(numba_threads(default_threads()))
    for no_return, rays in sets:
        if nr > 0 or not no_return:
            grid.carve_rays(*rays, step, no_return=no_return)
    return grid


def run(ws: Workspace, cfg: SkyplanConfig | None = None, progress: bool = True) -> FuseResult:
    """Fuse ``WS/scan/`` into ``WS/voxels/``."""
    started = time.time()
    cfg = cfg or ws.load_config()
    pl, fu = cfg.planning, cfg.fuse
    if not ws.scan_frames.exists():
        raise InputError("no scan in this workspace", str(ws.scan_frames),
                         "run `skyplan scan` or `skyplan import-depth` first")
    scan = read_scan(ws.scan_dir)
    for f in scan.frames:  # fail before any work on a missing frame
        if not scan.depth_path(f).is_file():
            raise InputError(f"depth file of frame {f.index} is missing", str(scan.depth_path(f)),
                             "restore the file or remove the frame from frames.json")
    cams = np.array([f.world_T_cam[:3, 3] for f in scan.frames]).reshape(-1, 3)
    if len(cams):
        lo, hi = cams.min(axis=0), cams.max(axis=0)
        check_one_workspace(lo, hi, cfg, str(ws.scan_frames), scanned=True)
        check_grid(grid_voxels(lo, hi, pl.occupancy_voxel_m, fu.border_voxels), cfg,
                   f"fusing {len(scan.frames)} frames", str(ws.scan_frames))
    timings: dict[str, float] = {}
    names = [ws.tsdf, ws.surface, ws.voxel_mesh, ws.occupancy]
    with atomic_dir(ws.voxels_dir) as tmp:
        vm, facts = _fuse_into(tmp, ws, cfg, scan, timings, progress)
    lo, hi = vm.bounds
    state = vm.state
    res = FuseResult(
        frames=len(scan.frames), **facts, bounds_min=np.round(lo, 3).tolist(),
        bounds_max=np.round(hi, 3).tolist(), grid_shape=list(vm.shape),
        unknown_fraction=float(np.mean(state == UNKNOWN)),
        free_fraction=float(np.mean(state == FREE)),
        occupied_fraction=float(np.mean(state == OCCUPIED)),
        timings_s={k: round(v, 3) for k, v in timings.items()}, outputs=names)
    summary = {k: getattr(res, k) for k in (
        "frames", "valid_pixels", "tsdf_blocks", "tsdf_voxels", "surface_points",
        "mesh_triangles", "surface_area_m2", "bounds_min", "bounds_max", "grid_shape",
        "unknown_fraction", "timings_s")}
    record(ws, "fuse", cfg, started, extra={"summary": summary})
    return res


def _fuse_into(tmp: Path, ws: Workspace, cfg: SkyplanConfig, scan: ScanSet,
               timings: dict[str, float], progress: bool) -> tuple[VoxelMap, dict]:
    """Integrate, extract and write the TSDF and meshes into ``tmp``, drop them, then build,
    write and return the occupancy grid (the peak memory is the larger of the two stages,
    not their sum), with the fused map's facts."""
    fu = cfg.fuse
    dmax = depth_limit(cfg, scan)
    t = time.perf_counter()
    tsdf, carve, stats = integrate_frames(cfg, scan, progress=progress)
    _check_pixels(stats, scan, dmax)
    timings["integrate_s"] = time.perf_counter() - t

    t = time.perf_counter()
    pts, nrm = tsdf.surface(fu.weight_threshold)
    mesh = tsdf.mesh(fu.weight_threshold)
    if len(pts) == 0 or len(mesh.triangles) == 0:
        raise InputError(
            f"the {len(scan.frames)} frames fused into no surface (weight threshold "
            f"{fu.weight_threshold:g})", str(ws.scan_frames),
            "check the depth frames and poses, or lower fuse.weight_threshold")
    timings["extract_s"] = time.perf_counter() - t
    facts = {"valid_pixels": stats["valid"], "tsdf_blocks": tsdf.n_blocks,
             "tsdf_voxels": tsdf.n_observed_voxels(), "surface_points": len(pts),
             "mesh_triangles": len(mesh.triangles),
             "surface_area_m2": float(mesh.get_surface_area())}

    t = time.perf_counter()
    # weak: any observed zero crossing and every observed voxel behind a surface (tsdf < 0)
    weak = tsdf.weak_points(fu.occupancy_weight_threshold)
    timings["occupancy_s"] = time.perf_counter() - t

    t = time.perf_counter()
    need = (tsdf.n_blocks * fu.block_resolution ** 3 * 8 + len(pts) * 24
            + len(mesh.vertices) * 24 + len(mesh.triangles) * 13)
    check_disk(ws.root, 1.2 * need, "writing voxels/")  # Open3D aborts on a full disk
    tsdf.save(tmp / ws.tsdf.name)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.normals = o3d.utility.Vector3dVector(nrm)
    _write_ply(tmp / ws.surface.name, pc)
    _write_ply(tmp / ws.voxel_mesh.name, mesh)
    tri_mesh = (np.array(mesh.vertices), np.array(mesh.triangles))
    del tsdf, pc, mesh, nrm
    timings["write_s"] = time.perf_counter() - t

    t = time.perf_counter()
    # occupied: the fused surface densified over its mesh
    grid = build_occupancy(cfg, carve, pts, dmax, weak, tri_mesh)
    del carve, weak, tri_mesh, pts
    state = grid.state()
    origin, voxel = grid.origin, grid.voxel_size
    del grid
    vm = VoxelMap(state=state, esdf=esdf_from_state(state, voxel), origin=origin,
                  voxel_size=voxel)
    timings["occupancy_s"] += time.perf_counter() - t

    t = time.perf_counter()
    check_disk(ws.root, 1.2 * state.size * 5, "writing voxels/")
    write_voxel_map(tmp / ws.occupancy.name, vm)
    timings["write_s"] += time.perf_counter() - t
    return vm, facts


def _write_ply(path: Path, geom) -> None:
    if isinstance(geom, o3d.geometry.TriangleMesh):
        ok = o3d.io.write_triangle_mesh(str(path), geom, write_ascii=False)
    else:
        ok = o3d.io.write_point_cloud(str(path), geom, write_ascii=False)
    if not ok:
        raise InputError("could not write PLY", str(path), "check the disk and permissions")
