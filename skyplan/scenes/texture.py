"""Procedural solid texture of the ground-truth scenes (contract 2).

``albedo(points, seed)`` colours any 3D point deterministically from its position alone, so
every photo of the same surface agrees and no pattern repeats (repeating patterns make
structure-from-motion match the wrong places). The texture is a sum of value-noise octaves,
each on its own randomly rotated and offset integer lattice with hashed corner values (no
table, hence no period), wavelengths from ``coarsest_m`` down to ``finest_m``; each octave
adds its scalar noise along its own random colour axis: chroma axes for the three coarsest
(hue patches), mostly-luminance axes, through a steep tanh, for the finer ones (sharp blobs
of local contrast, which is what SIFT sees). A contrast curve keeps the result colourful.

With ``footprint_m`` (the size of the surface patch one pixel sees) octaves finer than two
footprints fade out: cheap texture-space anti-aliasing, the idea behind mip-mapping.
All work is vectorised float32/uint32 numpy on contiguous coordinate arrays.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

_M1 = np.uint32(0x9E3779B1)
_M2 = np.uint32(0x85EBCA77)
_M3 = np.uint32(0xC2B2AE3D)
_M4 = np.uint32(0x27D4EB2F)
_S16 = np.uint32(16)
_INV16 = np.float32(2.0 / 65535.0)
_N_HUE = 3  # coarse octaves that carry the hue
_DECAY = 1.0
_LUM_GAIN = 1.6
_SHARP = 3.0  # steepness of the fine octaves' contrast curve (sharper blobs for SIFT)


def _octave_params(seed: int, n: int):
    """Per-octave rotation (n,3,3), lattice offset (n,3), salts (n,) and colour axes (n,3)."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x7E57])
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    rot = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)
    offset = rng.uniform(0.0, 4096.0, size=(n, 3))
    salts = rng.integers(1, 2**32 - 1, size=n, dtype=np.uint64).astype(np.uint32)
    colour = rng.normal(size=(n, 3))
    colour /= np.linalg.norm(colour, axis=1, keepdims=True)
    # coarse octaves: chroma (mixed-sign colour axes); finer ones: mostly luminance
    colour[_N_HUE:] = 0.55 + 0.45 * colour[_N_HUE:]
    chroma = colour[:_N_HUE] - colour[:_N_HUE].mean(axis=1, keepdims=True)  # no grey part
    colour[:_N_HUE] = 1.1 * chroma / np.linalg.norm(chroma, axis=1, keepdims=True)
    return rot, offset, salts, colour.astype(np.float32)


def _noise(c: tuple[np.ndarray, np.ndarray, np.ndarray], salt: np.uint32) -> np.ndarray:
    """Trilinear value noise in [-1, 1] of lattice coordinates ``c`` (3 float32 arrays)."""
    n = c[0].shape[0]
    w0, w1, hb = [], [], []
    for axis, m in zip(c, (_M1, _M2, _M3), strict=True):
        b = np.floor(axis)
        f = axis - b
        f = f * f * (np.float32(3.0) - np.float32(2.0) * f)  # smoothstep fade
        w1.append(f)
        w0.append(np.float32(1.0) - f)
        hb.append(b.astype(np.int32).view(np.uint32) * m)
    out = np.zeros(n, np.float32)
    h = np.empty(n, np.uint32)
    tf = np.empty(n, np.float32)
    for dx in (0, 1):
        hx = hb[0] + _M1 if dx else hb[0]
        wx = w1[0] if dx else w0[0]
        for dy in (0, 1):
            hxy = hx ^ (hb[1] + _M2 if dy else hb[1]) ^ salt
            wxy = wx * (w1[1] if dy else w0[1])
            for dz in (0, 1):
                np.bitwise_xor(hxy, hb[2] + _M3 if dz else hb[2], out=h)
                h *= _M4  # integer hash of the lattice corner
                h ^= h >> _S16
                h *= _M2
                np.right_shift(h, _S16, out=h)
                tf[:] = h
                tf *= wxy * (w1[2] if dz else w0[2])
                out += tf
    out *= _INV16
    out -= np.float32(1.0)
    return out


def albedo(points: np.ndarray, seed: int, footprint_m: np.ndarray | float | None = None,
           finest_m: float = 0.01, coarsest_m: float = 3.0, chunk: int = 1 << 17,
           threads: int = 2) -> np.ndarray:
    """Colour (N,3) float32 in [0,1] of 3D ``points`` (N,3) metres, deterministic in ``seed``.

    ``footprint_m``: optional per-point (or scalar) pixel footprint in metres; octaves whose
    wavelength is under two footprints fade out (anti-aliasing). Chunks of points run on
    ``threads`` threads (numpy releases the GIL); the result does not depend on either.
    """
    pts = np.asarray(points).reshape(-1, 3)  # float32 or float64; chunks go to float32
    n_oct = max(_N_HUE + 1, int(np.ceil(np.log2(coarsest_m / finest_m))) + 1)
    rot, offset, salts, colour = _octave_params(seed, n_oct)
    wavelengths = coarsest_m / 2.0 ** np.arange(n_oct)
    amps = (_DECAY ** np.arange(n_oct)).astype(np.float32)
    amps[_N_HUE:] *= _LUM_GAIN  # luminance octaves are single-channel: more weight
    fp = None if footprint_m is None else np.broadcast_to(
        np.asarray(footprint_m, dtype=np.float32), (pts.shape[0],))
    out = np.empty((pts.shape[0], 3), dtype=np.float32)

    def one_chunk(s: int) -> None:
        p = np.ascontiguousarray(pts[s:s + chunk].T, dtype=np.float32)  # (3, n)
        acc = np.zeros((3, p.shape[1]), dtype=np.float32)
        for k in range(n_oct):
            a = amps[k]
            if fp is not None:
                # full strength at >= 4 footprints per wavelength, gone at 2
                ratio = np.float32(wavelengths[k]) / np.maximum(fp[s:s + chunk], 1e-9)
                fade = np.clip(ratio * np.float32(0.5) - np.float32(1.0), 0.0, 1.0)
                if not fade.any():
                    continue
                a = a * fade
            m = (rot[k] / wavelengths[k]).astype(np.float32)
            coords = tuple(m[i, 0] * p[0] + m[i, 1] * p[1] + m[i, 2] * p[2]
                           + np.float32(offset[k, i]) for i in range(3))
            v = _noise(coords, salts[k])
            if k >= _N_HUE:
                v = np.tanh(np.float32(_SHARP) * v)
            acc += colour[k][:, None] * (v * a)
        rgb = np.float32(0.5) + np.float32(0.5) * np.tanh(np.float32(1.3) * acc)
        lum = rgb.mean(axis=0, keepdims=True)
        rgb = np.clip(lum + np.float32(1.3) * (rgb - lum), 0.0, 1.0)
        out[s:s + chunk] = (rgb * np.float32(0.88) + np.float32(0.08)).T

    starts = range(0, pts.shape[0], chunk)
    if threads > 1 and len(starts) > 1:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(one_chunk, starts))
    else:
        for s in starts:
            one_chunk(s)
    return out
