"""``WS/images/``: photos with EXIF, ``poses.json`` and the planned poses as a COLMAP model.

``NNNNN_<drone>_s<k>.jpg``: flight index (0-based, drones -> sorties -> waypoints order),
drone id, sortie index k (0-based index into that drone's ``sorties`` in routes.json).
EXIF: Make/Model, DateTime, PixelX/YDimension, FocalLength (mm), FocalPlaneX/YResolution
(pixels per cm of the *rendered* image, so focal_px = FocalLength * resolution exactly),
FocalLengthIn35mmFilm, GPS latitude/longitude/altitude (WGS84; altitude in the height reference
of ``cfg.geo``) and GPSImgDirection (camera heading).

``poses.json``: a list of {``image``, ``viewpoint_id``, ``drone``, ``sortie``, ``world_T_cam``
(4x4 OpenCV camera-to-world, ENU metres), ``K`` (3x3), ``width``, ``height``}.

``planned/``: COLMAP text model (``cameras.txt``, ``images.txt``, empty ``points3D.txt``) of
the planned poses, one PINHOLE camera, readable by COLMAP and pycolmap. ``route`` writes the
same model at full camera resolution as ``WS/planned/`` (:func:`planned_poses`), so a real
site has it before any photo exists.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import piexif

from skyplan.fileio import read_json, write_json, write_text
from skyplan.formats.fields import parsing

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff")


def image_name(index: int, drone: str, sortie: int) -> str:
    return f"{index:05d}_{drone}_s{sortie}.jpg"


@dataclass
class PoseRecord:
    image: str
    viewpoint_id: int | None
    drone: str
    sortie: int
    world_T_cam: np.ndarray
    K: np.ndarray
    width: int
    height: int

    @property
    def centre(self) -> np.ndarray:
        return self.world_T_cam[:3, 3]


def write_poses(path: str | Path, poses: list[PoseRecord]) -> None:
    write_json(path, [{
        "image": p.image, "viewpoint_id": None if p.viewpoint_id is None else int(p.viewpoint_id),
        "drone": p.drone, "sortie": int(p.sortie),
        "world_T_cam": [[round(float(v), 9) for v in row] for row in p.world_T_cam],
        "K": [[round(float(v), 6) for v in row] for row in p.K],
        "width": int(p.width), "height": int(p.height)} for p in poses])


def read_poses(path: str | Path) -> list[PoseRecord]:
    data = read_json(path, "pose list", kind=list)
    with parsing("pose list", str(path), "rerun `skyplan capture`"):
        return [PoseRecord(image=str(d["image"]), viewpoint_id=d["viewpoint_id"],
                           drone=str(d["drone"]), sortie=int(d["sortie"]),
                           world_T_cam=np.asarray(d["world_T_cam"], dtype=float).reshape(4, 4),
                           K=np.asarray(d["K"], dtype=float).reshape(3, 3),
                           width=int(d["width"]), height=int(d["height"])) for d in data]


# --- COLMAP text model -------------------------------------------------------------------------
def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z), w >= 0."""
    tr = np.trace(R)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def planned_poses(routes, cam) -> list[PoseRecord]:
    """The photos of ``routes`` in flight order (drones -> sorties -> waypoints) as poses of
    the pinhole ``cam``, named as `capture` names them."""
    from skyplan.geometry.angles import world_T_cam

    shots = [(d.id, k, w) for d in routes.drones for k, s in enumerate(d.sorties)
             for w in s.waypoints if w.viewpoint_id is not None]
    return [PoseRecord(image=image_name(i, d, k), viewpoint_id=int(w.viewpoint_id), drone=d,
                       sortie=k, world_T_cam=world_T_cam(np.asarray(w.position, float),
                                                         w.yaw_deg, w.pitch_deg),
                       K=cam.K, width=cam.width, height=cam.height)
            for i, (d, k, w) in enumerate(shots)]


def write_colmap_text_model(folder: str | Path, poses: list[PoseRecord]) -> None:
    """Planned poses as a COLMAP text model; one PINHOLE camera per distinct (size, K)."""
    folder = Path(folder)
    cams: dict[tuple, int] = {}
    cam_lines, img_lines = [], []
    for p in poses:
        key = (p.width, p.height, *np.round(p.K[[0, 1, 0, 1], [0, 1, 2, 2]], 6))
        if key not in cams:
            cams[key] = len(cams) + 1
            cam_lines.append(f"{cams[key]} PINHOLE {p.width} {p.height} "
                             f"{key[2]:.6f} {key[3]:.6f} {key[4]:.6f} {key[5]:.6f}")
    for i, p in enumerate(poses, start=1):
        R_cw = p.world_T_cam[:3, :3].T
        t_cw = -R_cw @ p.world_T_cam[:3, 3]
        q = _quat_wxyz(R_cw)
        key = (p.width, p.height, *np.round(p.K[[0, 1, 0, 1], [0, 1, 2, 2]], 6))
        img_lines.append(f"{i} {q[0]:.12f} {q[1]:.12f} {q[2]:.12f} {q[3]:.12f} "
                         f"{t_cw[0]:.9f} {t_cw[1]:.9f} {t_cw[2]:.9f} {cams[key]} {p.image}")
        img_lines.append("")
    write_text(folder / "cameras.txt", "# Camera list with one line of data per camera:\n"
               "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
               f"# Number of cameras: {len(cam_lines)}\n" + "\n".join(cam_lines) + "\n")
    write_text(folder / "images.txt", "# Image list with two lines of data per image:\n"
               "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
               "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
               f"# Number of images: {len(poses)}, mean observations per image: 0\n"
               + "\n".join(img_lines) + "\n")
    write_text(folder / "points3D.txt", "# 3D point list with one line of data per point:\n"
               "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
               "# Number of points: 0, mean track length: 0\n")


# --- EXIF --------------------------------------------------------------------------------------
def _rat(x: float, den: int = 1_000_000) -> tuple[int, int]:
    f = Fraction(float(x)).limit_denominator(den)
    return (f.numerator, f.denominator)


def _dms(deg: float) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
    deg = abs(float(deg))
    d = int(deg)
    m = int((deg - d) * 60)
    s = (deg - d - m / 60.0) * 3600.0
    return ((d, 1), (m, 1), (int(round(s * 1_000_000)), 1_000_000))


def make_exif(width: int, height: int, focal_mm: float, sensor_width_mm: float,
              sensor_height_mm: float, make: str, model: str, lat: float, lon: float,
              alt: float, heading_deg: float | None = None,
              timestamp: float | None = None) -> bytes:
    """EXIF block of one photo (bytes for Pillow's ``save(exif=...)``)."""
    ts = time.strftime("%Y:%m:%d %H:%M:%S", time.gmtime(timestamp or 0.0))
    zeroth = {piexif.ImageIFD.Make: make.encode(), piexif.ImageIFD.Model: model.encode(),
              piexif.ImageIFD.DateTime: ts.encode(), piexif.ImageIFD.Software: b"skyplan"}
    exif = {piexif.ExifIFD.DateTimeOriginal: ts.encode(),
            piexif.ExifIFD.FocalLength: _rat(focal_mm, 1000),
            piexif.ExifIFD.FocalLengthIn35mmFilm: int(round(focal_mm * 36.0 / sensor_width_mm)),
            piexif.ExifIFD.FocalPlaneXResolution: _rat(width / (sensor_width_mm / 10.0)),
            piexif.ExifIFD.FocalPlaneYResolution: _rat(height / (sensor_height_mm / 10.0)),
            piexif.ExifIFD.FocalPlaneResolutionUnit: 3,  # centimetres
            piexif.ExifIFD.PixelXDimension: int(width),
            piexif.ExifIFD.PixelYDimension: int(height)}
    gps = {piexif.GPSIFD.GPSVersionID: (2, 3, 0, 0),
           piexif.GPSIFD.GPSLatitudeRef: b"N" if lat >= 0 else b"S",
           piexif.GPSIFD.GPSLatitude: _dms(lat),
           piexif.GPSIFD.GPSLongitudeRef: b"E" if lon >= 0 else b"W",
           piexif.GPSIFD.GPSLongitude: _dms(lon),
           piexif.GPSIFD.GPSAltitudeRef: 0 if alt >= 0 else 1,
           piexif.GPSIFD.GPSAltitude: _rat(abs(alt), 1000),
           piexif.GPSIFD.GPSMapDatum: b"WGS-84"}
    if heading_deg is not None:
        gps[piexif.GPSIFD.GPSImgDirectionRef] = b"T"
        gps[piexif.GPSIFD.GPSImgDirection] = _rat(float(heading_deg) % 360.0, 1000)
    return piexif.dump({"0th": zeroth, "Exif": exif, "GPS": gps, "1st": {}})


@dataclass
class ExifInfo:
    """What an image's EXIF tells about its camera and position (None where absent)."""

    focal_px: float | None
    lat: float | None
    lon: float | None
    alt: float | None
    make: str | None
    model: str | None


def _f(v: Any) -> float:
    return v[0] / v[1] if isinstance(v, tuple) else float(v)


def read_exif(path: str | Path, width: int, height: int) -> ExifInfo:
    """Camera focal length in pixels and GPS position from an image's EXIF."""
    try:
        d = piexif.load(str(path))
    except Exception:  # no EXIF segment or a format piexif cannot parse
        d = {"0th": {}, "Exif": {}, "GPS": {}}
    ex, gps, zeroth = d.get("Exif", {}), d.get("GPS", {}), d.get("0th", {})
    focal_px = None
    try:
        fmm = _f(ex[piexif.ExifIFD.FocalLength]) if piexif.ExifIFD.FocalLength in ex else None
        res = ex.get(piexif.ExifIFD.FocalPlaneXResolution)
        unit = ex.get(piexif.ExifIFD.FocalPlaneResolutionUnit, 2)
        ref_w = ex.get(piexif.ExifIFD.PixelXDimension, width)
        if fmm and res and _f(res) > 0 and unit in (2, 3, 4, 5):
            per_mm = _f(res) / {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}[unit]
            focal_px = fmm * per_mm * (width / ref_w if ref_w else 1.0)
        elif ex.get(piexif.ExifIFD.FocalLengthIn35mmFilm):
            focal_px = ex[piexif.ExifIFD.FocalLengthIn35mmFilm] / 36.0 * max(width, height)
    except (ZeroDivisionError, TypeError, ValueError, KeyError):
        focal_px = None
    lat = lon = alt = None
    try:
        if piexif.GPSIFD.GPSLatitude in gps and piexif.GPSIFD.GPSLongitude in gps:
            def deg(v: Any) -> float:
                return _f(v[0]) + _f(v[1]) / 60.0 + _f(v[2]) / 3600.0
            lat = deg(gps[piexif.GPSIFD.GPSLatitude])
            if gps.get(piexif.GPSIFD.GPSLatitudeRef, b"N") in (b"S", "S"):
                lat = -lat
            lon = deg(gps[piexif.GPSIFD.GPSLongitude])
            if gps.get(piexif.GPSIFD.GPSLongitudeRef, b"E") in (b"W", "W"):
                lon = -lon
            alt = _f(gps[piexif.GPSIFD.GPSAltitude]) if piexif.GPSIFD.GPSAltitude in gps else 0.0
            if gps.get(piexif.GPSIFD.GPSAltitudeRef, 0) in (1, b"\x01"):
                alt = -alt
    except (ZeroDivisionError, TypeError, ValueError, IndexError):
        lat = lon = alt = None

    def txt(v: Any) -> str | None:
        return v.decode(errors="replace").strip("\x00 ") if isinstance(v, bytes) else None

    return ExifInfo(focal_px=focal_px, lat=lat, lon=lon, alt=alt,
                    make=txt(zeroth.get(piexif.ImageIFD.Make)),
                    model=txt(zeroth.get(piexif.ImageIFD.Model)))
