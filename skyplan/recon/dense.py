"""Dense reconstruction on the CPU: rectified-pair semi-global matching, multi-view
consistency, TSDF meshing.

For every registered photo (the *reference*):

1. **Pairs.** Candidates are the photos it has verified matches with (the view graph the
   sparse stage matched); for each the triangulation angle ``α`` at the reference's median
   scene depth and the optical-axis angle ``θ`` follow from the SfM poses. A pair is usable
   when ``min_angle ≤ α ≤ max_angle`` and ``θ ≤ max_axis_angle`` (rectification of strongly
   converging views stretches the images), scored ``inliers · min(1, α / good_angle)``;
   the ``pairs`` best are matched, the ``views`` best are the consistency partners.
2. **Stereo.** Both photos are undistorted and rectified (``cv2.stereoRectify``; vertical
   pairs are transposed so epipolar lines are rows), the disparity search range comes from the
   sparse points in front of the reference (2nd–98th depth percentile, widened by
   ``depth_margin``), and OpenCV's semi-global matcher (``StereoSGBM``, 3-way) runs in both
   directions (the right-to-left map by mirroring). A disparity survives the left–right check
   ``|d_L(x) − d_R(x − d_L(x))| ≤ lr_max_diff`` px, SGBM's uniqueness ratio, and a texture
   test (local grey-level standard deviation ≥ ``min_texture``).
3. **Depth map.** Surviving pixels are triangulated and z-buffered into the reference's
   undistorted pinhole image; the per-pair depth maps are combined by their median.
4. **Multi-view consistency.** Each depth pixel is projected into the depth maps of the
   reference's consistency partners; it is *consistent* with a partner when the depths agree
   within ``consistency_rel`` (relative). Pixels consistent with fewer than ``min_consistent``
   partners are dropped.
5. **Fusion.** The consistent points of all photos (coloured from the reference photo) are
   averaged per voxel -> ``dense.ply``; the voxel is ``voxel_m`` or, when 0, ``voxel_px``
   times the median pixel footprint (median sparse depth / focal length) of the photos at the
   dense scale. The filtered depth maps are integrated into a TSDF
   (``skyplan.geometry.tsdf.WeightedTSDF``, unit weights, the same voxels,
   4-voxel truncation) whose marching-cubes surface, kept where the weight reaches
   ``mesh_min_weight``, is ``mesh.ply``.
"""

from __future__ import annotations

import resource
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skyplan.config.reconstruct import DenseConfig
from skyplan.ui import track


@dataclass
class View:
    """One registered photo: undistorted pinhole intrinsics at the dense scale, pose, image."""

    image_id: int
    name: str
    K: np.ndarray               # 3x3, for the (scaled) undistorted image
    K_dist: np.ndarray          # 3x3 of the original photo (scaled)
    dist: np.ndarray            # OpenCV distortion coefficients
    R: np.ndarray               # cam_from_world rotation
    t: np.ndarray               # cam_from_world translation
    size: tuple[int, int]       # (width, height) at the dense scale
    scale: float

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t

    @property
    def world_T_cam(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R.T
        T[:3, 3] = self.centre
        return T


@dataclass
class DenseResult:
    points: np.ndarray
    colors: np.ndarray
    mesh: Any
    stats: dict[str, Any] = field(default_factory=dict)


def _views(rec: Any, max_size: int) -> list[View]:
    out = []
    for iid in sorted(rec.reg_image_ids()):
        img = rec.images[iid]
        cam = rec.cameras[img.camera_id]
        w, h = int(cam.width), int(cam.height)
        s = min(1.0, max_size / max(w, h))
        K = np.asarray(cam.calibration_matrix(), float).copy()
        K[:2] *= s
        p = list(cam.params)
        model = cam.model.name
        dist = np.zeros(5)
        if model in ("SIMPLE_RADIAL", "RADIAL"):
            dist[0] = p[3]
            if model == "RADIAL":
                dist[1] = p[4]
        elif model == "OPENCV":
            dist[:4] = p[4:8]
        T = img.cam_from_world().matrix()
        out.append(View(image_id=iid, name=img.name, K=K, K_dist=K.copy(), dist=dist,
                        R=np.asarray(T[:, :3], float), t=np.asarray(T[:, 3], float),
                        size=(max(1, round(w * s)), max(1, round(h * s))), scale=s))
    return out


def _sparse_depths(views: list[View], xyz: np.ndarray) -> np.ndarray:
    """(V, 3): 2nd percentile, median, 98th percentile depth of sparse points in frame."""
    out = np.zeros((len(views), 3))
    for k, v in enumerate(views):
        pc = xyz @ v.R.T + v.t
        z = pc[:, 2]
        front = z > 1e-6
        uv = pc[front, :2] / z[front, None] @ v.K[:2, :2].T + v.K[:2, 2]
        w, h = v.size
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        zz = z[front][inside]
        out[k] = np.percentile(zz, [2, 50, 98]) if len(zz) >= 10 else 0.0
    return out


def choose_pairs(views: list[View], links: dict[tuple[int, int], int], depths: np.ndarray,
                 prm: DenseConfig) -> tuple[list[list[int]], list[list[int]]]:
    """Per reference view: the stereo partners and the consistency partners (indices)."""
    index = {v.image_id: k for k, v in enumerate(views)}
    V = len(views)
    if not links:
        return [[] for _ in range(V)], [[] for _ in range(V)]
    ab = np.array([(index[a], index[b], n) for (a, b), n in links.items()
                   if a in index and b in index], dtype=np.int64).reshape(-1, 3)
    i = np.concatenate([ab[:, 0], ab[:, 1]])
    j = np.concatenate([ab[:, 1], ab[:, 0]])
    inl = np.concatenate([ab[:, 2], ab[:, 2]]).astype(float)
    C = np.stack([v.centre for v in views])
    Z = np.stack([v.R[2] for v in views])
    base = np.linalg.norm(C[i] - C[j], axis=1)
    zmed = np.maximum(depths[i, 1], 1e-6)
    alpha = np.degrees(2 * np.arctan2(0.5 * base, zmed))
    theta = np.degrees(np.arccos(np.clip(np.einsum("nc,nc->n", Z[i], Z[j]), -1, 1)))
    ok = ((alpha >= prm.min_angle_deg) & (alpha <= prm.max_angle_deg)
          & (theta <= prm.max_axis_angle_deg) & (depths[i, 1] > 0))
    score = inl * np.minimum(1.0, alpha / prm.good_angle_deg)
    i, j, score = i[ok], j[ok], score[ok]
    order = np.lexsort((j, -score, i))
    i, j = i[order], j[order]
    start = np.searchsorted(i, np.arange(V))
    rank = np.arange(len(i)) - start[i]
    stereo = [[] for _ in range(V)]
    cons = [[] for _ in range(V)]
    for a, b, r in zip(i.tolist(), j.tolist(), rank.tolist(), strict=True):
        if r < prm.pairs:
            stereo[a].append(b)
        if r < prm.views:
            cons[a].append(b)
    return stereo, cons


def _undistorted(img: np.ndarray, v: View) -> np.ndarray:
    import cv2

    if v.scale != 1.0:
        img = cv2.resize(img, v.size, interpolation=cv2.INTER_AREA)
    if np.any(v.dist):
        img = cv2.undistort(img, v.K_dist, v.dist, None, v.K)
    return img


def _texture(gray: np.ndarray, k: int) -> np.ndarray:
    import cv2

    g = gray.astype(np.float32)
    m = cv2.blur(g, (k, k))
    m2 = cv2.blur(g * g, (k, k))
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def pair_depth(ref: View, src: View, g_ref: np.ndarray, g_src: np.ndarray,
               zrange: tuple[float, float], prm: DenseConfig) -> np.ndarray:
    """Depth map (H, W) of ``ref`` (undistorted pinhole) from one rectified SGBM pair; 0 =
    none. ``g_ref`` / ``g_src`` are the undistorted grey images."""
    import cv2

    w, h = ref.size
    R = src.R @ ref.R.T
    t = src.t - R @ ref.t
    zero = np.zeros(5)
    Kr, Ks = _cv_K(ref.K), _cv_K(src.K)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(Kr, zero, Ks, zero, (w, h), R,
                                                 t.reshape(3, 1),
                                                 flags=cv2.CALIB_ZERO_DISPARITY, alpha=1)
    vertical = abs(P2[1, 3]) > abs(P2[0, 3])
    axis = 1 if vertical else 0
    f = P1[axis, axis]
    B = abs(P2[axis, 3]) / f
    ref_left = P2[axis, 3] < 0             # the source sits at +axis of the reference
    m1 = cv2.initUndistortRectifyMap(Kr, zero, R1, P1, (w, h), cv2.CV_32FC1)
    m2 = cv2.initUndistortRectifyMap(Ks, zero, R2, P2, (w, h), cv2.CV_32FC1)
    a = cv2.remap(g_ref, *m1, cv2.INTER_LINEAR)
    b = cv2.remap(g_src, *m2, cv2.INTER_LINEAR)
    if vertical:
        a, b = a.T.copy(), b.T.copy()
    d_min = f * B / (zrange[1] * prm.depth_margin)
    d_max = f * B * prm.depth_margin / max(zrange[0], 1e-6)
    lo = int(np.floor(d_min))
    num = int(np.ceil((d_max - lo) / 16.0)) * 16
    num = max(num, 16)
    if num > prm.max_disparities:
        return np.zeros((h, w), np.float32)                # depth range too wide to search
    bs = prm.block_size
    sgbm = cv2.StereoSGBM_create(minDisparity=lo, numDisparities=num, blockSize=bs,
                                 P1=8 * bs * bs, P2=32 * bs * bs, disp12MaxDiff=-1,
                                 uniquenessRatio=prm.uniqueness_ratio, speckleWindowSize=50,
                                 speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    left, right = (a, b) if ref_left else (b, a)
    dL = _sgbm(sgbm, left, right, lo + num)
    dR = np.fliplr(_sgbm(sgbm, np.fliplr(right), np.fliplr(left), lo + num))
    invalid = lo - 0.5
    H2, W2 = dL.shape
    xs = np.arange(W2, dtype=np.float32)[None, :]
    if ref_left:
        d = dL
        other = np.clip(np.rint(xs - d), 0, W2 - 1).astype(np.int64)
        d_back = np.take_along_axis(dR, other, axis=1)
    else:
        d = dR
        other = np.clip(np.rint(xs + d), 0, W2 - 1).astype(np.int64)
        d_back = np.take_along_axis(dL, other, axis=1)
    tex = _texture(a, bs)
    ok = ((d > invalid) & (d_back > invalid) & (np.abs(d - d_back) <= prm.lr_max_diff_px)
          & (d > 0.5) & (tex >= prm.min_texture))
    yy, xx = np.nonzero(ok)
    dd = d[yy, xx]
    if vertical:
        xx, yy = yy, xx
    z = f * B / dd
    # rays of the reference's rectified camera (OpenCV pixel centres), back to its frame
    xr = (xx - P1[0, 2]) / P1[0, 0]
    yr = (yy - P1[1, 2]) / P1[1, 1]
    X = np.stack([xr * z, yr * z, z], axis=1) @ R1            # R1^T applied to row vectors
    return _zbuffer(X, ref.K, w, h, zrange, prm.depth_margin)


def _sgbm(sgbm: Any, left: np.ndarray, right: np.ndarray, pad: int) -> np.ndarray:
    """Disparity (px, float) of ``left``; both images padded on the left by ``pad`` columns
    first, since SGBM leaves the first minDisparity + numDisparities columns unmatched."""
    import cv2

    lp = cv2.copyMakeBorder(np.ascontiguousarray(left), 0, 0, pad, 0, cv2.BORDER_CONSTANT, 0)
    rp = cv2.copyMakeBorder(np.ascontiguousarray(right), 0, 0, pad, 0, cv2.BORDER_CONSTANT, 0)
    return sgbm.compute(lp, rp)[:, pad:].astype(np.float32) / 16.0


def _cv_K(K: np.ndarray) -> np.ndarray:
    """COLMAP intrinsics (pixel centres at +0.5) -> OpenCV's (pixel centres at integers)."""
    Kc = np.asarray(K, float).copy()
    Kc[:2, 2] -= 0.5
    return Kc


def _zbuffer(X: np.ndarray, K: np.ndarray, w: int, h: int, zrange: tuple[float, float],
             margin: float) -> np.ndarray:
    """Nearest depth per pixel of camera-frame points ``X`` (0 = none)."""
    z = X[:, 2]
    good = (z > zrange[0] / margin) & (z < zrange[1] * margin)
    X, z = X[good], z[good]
    u = np.floor(K[0, 0] * X[:, 0] / z + K[0, 2]).astype(np.int64)
    v = np.floor(K[1, 1] * X[:, 1] / z + K[1, 2]).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    flat = np.full(w * h, np.inf, np.float32)
    np.minimum.at(flat, v[inside] * w + u[inside], z[inside].astype(np.float32))
    flat[~np.isfinite(flat)] = 0.0
    return flat.reshape(h, w)


def combine_depths(st: np.ndarray) -> np.ndarray:
    """Median over the pair depth maps (K, H, W) of the valid (> 0) values; 0 = none."""
    if len(st) == 1:
        return st[0]
    srt = np.sort(np.where(st > 0, st, np.inf), axis=0)
    n = (st > 0).sum(axis=0)
    lo = np.take_along_axis(srt, np.maximum((n - 1) // 2, 0)[None], axis=0)[0]
    hi = np.take_along_axis(srt, np.maximum(n // 2, 0)[None], axis=0)[0]
    out = np.where(n > 0, 0.5 * (lo + hi), 0.0)
    return out.astype(np.float32)


def _backproject(depth: np.ndarray, v: View) -> tuple[np.ndarray, np.ndarray]:
    """World points of the valid pixels of ``depth`` and their flat pixel indices."""
    h, w = depth.shape
    idx = np.flatnonzero(depth > 0)
    z = depth.ravel()[idx].astype(float)
    uu, vv = idx % w + 0.5, idx // w + 0.5
    pc = np.stack([(uu - v.K[0, 2]) / v.K[0, 0] * z, (vv - v.K[1, 2]) / v.K[1, 1] * z, z], 1)
    return (pc - v.t) @ v.R, idx


def consistency(depths: list[np.ndarray], views: list[View], partners: list[list[int]],
                rel: float) -> list[np.ndarray]:
    """Per view: for each valid pixel (flat order), the number of consistent partners."""
    out = []
    for k, v in enumerate(views):
        pw, _ = _backproject(depths[k], v)
        count = np.zeros(len(pw), np.int32)
        for m in partners[k]:
            o = views[m]
            pc = pw @ o.R.T + o.t
            z = pc[:, 2]
            w, h = o.size
            front = z > 1e-6
            u = np.full(len(z), -1, np.int64)
            vv = np.full(len(z), -1, np.int64)
            u[front] = np.floor(o.K[0, 0] * pc[front, 0] / z[front] + o.K[0, 2])
            vv[front] = np.floor(o.K[1, 1] * pc[front, 1] / z[front] + o.K[1, 2])
            inside = front & (u >= 0) & (u < w) & (vv >= 0) & (vv < h)
            zo = np.zeros(len(z), np.float32)
            zo[inside] = depths[m][vv[inside], u[inside]]
            count += (inside & (zo > 0) & (np.abs(zo - z) <= rel * z)).astype(np.int32)
        out.append(count)
    return out


def voxel_average(points: np.ndarray, colors: np.ndarray, voxel: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Mean point and colour per voxel, voxels in sorted key order (deterministic)."""
    if len(points) == 0:
        return points, colors
    ijk = np.floor(points / voxel).astype(np.int64)
    ijk -= ijk.min(axis=0)
    dims = ijk.max(axis=0) + 1
    keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, inv, cnt = np.unique(keys, return_inverse=True, return_counts=True)
    n = len(cnt)
    p = np.stack([np.bincount(inv, points[:, c], n) for c in range(3)], 1) / cnt[:, None]
    col = np.stack([np.bincount(inv, colors[:, c], n) for c in range(3)], 1) / cnt[:, None]
    return p, col


def run_dense(rec: Any, links: dict[tuple[int, int], int], image_dir: Path,
              prm: DenseConfig, progress: bool = True) -> DenseResult:
    """Depth maps -> consistency filter -> coloured points and TSDF mesh (module docstring)."""
    import cv2

    from skyplan.geometry.tsdf import WeightedTSDF

    t0 = time.time()
    timings: dict[str, float] = {}
    views = _views(rec, prm.max_image_size)
    xyz = np.array([p.xyz for p in rec.points3D.values()], float).reshape(-1, 3)
    zr = _sparse_depths(views, xyz)
    stereo, partners = choose_pairs(views, links, zr, prm)
    colour, grey = [], []
    for v in views:
        bgr = cv2.imread(str(image_dir / v.name), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read {image_dir / v.name}")
        und = _undistorted(bgr, v)
        colour.append(und)
        grey.append(cv2.cvtColor(und, cv2.COLOR_BGR2GRAY))
    timings["load_s"] = time.time() - t0
    t = time.time()
    depths = []
    it = track(range(len(views)), "dense: stereo depth maps") if progress else range(len(views))
    for k in it:
        v = views[k]
        w, h = v.size
        maps = [pair_depth(v, views[m], grey[k], grey[m], (zr[k, 0], zr[k, 2]), prm)
                for m in stereo[k]] if zr[k, 1] > 0 else []
        if not maps:
            depths.append(np.zeros((h, w), np.float32))
            continue
        depths.append(combine_depths(np.stack(maps)))
    timings["stereo_s"] = time.time() - t
    t = time.time()
    counts = consistency(depths, views, partners, prm.consistency_rel)
    pts, cols, filtered = [], [], []
    for k, v in enumerate(views):
        pw, idx = _backproject(depths[k], v)
        keep = counts[k] >= prm.min_consistent
        pts.append(pw[keep])
        cols.append(colour[k].reshape(-1, 3)[idx[keep], ::-1].astype(float) / 255.0)
        d = np.zeros(depths[k].size, np.float32)
        d[idx[keep]] = depths[k].ravel()[idx[keep]]
        filtered.append(d.reshape(depths[k].shape))
    raw = int(sum(int((d > 0).sum()) for d in depths))
    P = np.concatenate(pts) if pts else np.zeros((0, 3))
    Cc = np.concatenate(cols) if cols else np.zeros((0, 3))
    timings["consistency_s"] = time.time() - t
    t = time.time()
    with_depth = zr[:, 1] > 0
    px = float(np.median(zr[with_depth, 1] / np.array([v.K[0, 0] for v in views])[with_depth])
               ) if with_depth.any() else 0.01
    voxel = prm.voxel_m or prm.voxel_px * px
    points, colors = voxel_average(P, Cc, voxel)
    timings["fusion_s"] = time.time() - t
    t = time.time()
    zmax = float(zr[:, 2].max() * prm.depth_margin) if len(zr) else 1.0
    tsdf = WeightedTSDF(voxel, 4.0, 8, max(20000, len(points) // 64), zmax)
    for k, v in enumerate(views):
        if (filtered[k] > 0).any():
            tsdf.integrate(filtered[k], v.K, v.world_T_cam)
    mesh = tsdf.mesh(prm.mesh_min_weight)
    timings["mesh_s"] = time.time() - t
    stats = {
        "method": "cpu: rectified-pair OpenCV StereoSGBM (3-way) + left-right check + "
                  "multi-view consistency + voxel fusion; Open3D TSDF marching cubes",
        "voxel_m": round(voxel, 5), "median_pixel_footprint_m": round(px, 5),
        "views": len(views), "views_with_depth": int(sum((d > 0).any() for d in filtered)),
        "stereo_pairs": int(sum(len(s) for s in stereo)),
        "depth_pixels": raw, "consistent_pixels": int(len(P)), "points": int(len(points)),
        "mesh_vertices": int(len(mesh.vertices)), "mesh_triangles": int(len(mesh.triangles)),
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "params": prm.model_dump()}
    return DenseResult(points=points, colors=colors, mesh=mesh, stats=stats)
