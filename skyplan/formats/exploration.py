"""``WS/scan/exploration.json``: what `skyplan explore` flew and saw, over time.

``format`` "skyplan-exploration", ``version`` 1; ``block`` / ``region`` {``min``, ``max``} (the
block explored and the map grid, local ENU m); ``voxel_m``; ``drones``: list of {``id``,
``airport``, ``path`` ([x, y, z] flown polyline, airport to airport, workspace frame),
``length_m``, ``duration_s`` (take-off and landing included), ``batteries`` (duration over the
usable endurance of one battery), ``senses``, ``tasks``, ``stop``}; ``length_m`` (fleet total),
``makespan_s``, ``makespan_batteries``, ``legs``, ``senses``; ``timeline``: list of {``elapsed_s``
(latest drone clock), ``fleet_length_m``, ``tasks`` (open view tasks), ``observed_surface_m2``,
``occupied_surface_m2``, ``free_fraction``, ``unknown_fraction`` (of the block)}; ``final``: the
last of those map statistics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from skyplan.errors import InputError
from skyplan.fileio import read_json, write_json

FORMAT = "skyplan-exploration"


def write_exploration(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``exploration.json`` (paths rounded to the millimetre)."""
    out = dict(data, format=FORMAT, version=1)
    out["drones"] = [dict(d, path=np.round(np.asarray(d["path"], float), 3).tolist())
                     for d in data["drones"]]
    write_json(path, out)


def read_exploration(path: str | Path) -> dict[str, Any]:
    """Read ``exploration.json``; each drone's ``path`` as an (N, 3) array."""
    data = read_json(path, "exploration record")
    if data.get("format") != FORMAT or not isinstance(data.get("drones"), list):
        raise InputError("not a skyplan exploration record", str(path),
                         "rerun `skyplan explore`")
    for d in data["drones"]:
        p = np.asarray(d.get("path", []), float)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
            raise InputError(f"drone {d.get('id')}: path is not a list of [x, y, z] points",
                             str(path), "rerun `skyplan explore`")
        d["path"] = p
    return data
