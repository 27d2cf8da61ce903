"""A sortie never holds more viewpoints than its mission app can take (one file per sortie)."""

import numpy as np

from skyplan.config import config_from_dict
from skyplan.geometry.tsp import split_sorties
from skyplan.steps.route import sortie_cap


def test_split_respects_the_node_cap_with_the_fewest_sorties():
    n = 10  # unlimited battery: only the cap splits; the optimum is ceil(10 / 3) = 4 sorties
    sp = split_sorties(np.ones(n), np.full(n - 1, 0.1), np.zeros(n), 0.0, 1e9, 1e9, 0.0,
                       max_nodes=3)
    sizes = [b - a + 1 for a, b in sp.ranges]
    assert len(sizes) == 4 and max(sizes) <= 3 and sum(sizes) == n
    assert len(split_sorties(np.ones(n), np.full(n - 1, 0.1), np.zeros(n), 0.0, 1e9, 1e9,
                             0.0).ranges) == 1


def test_cap_follows_the_strictest_configured_app():
    litchi = config_from_dict({"export": {"formats": ["litchi-csv", "kml"],
                                          "litchi_max_waypoints": 99}})
    assert sortie_cap(litchi) == int(0.9 * 99) - 2
    assert sortie_cap(config_from_dict({"export": {"formats": ["kml", "geojson"]}})) is None
