from pathlib import Path

import pytest

from skyplan.config import SkyplanConfig, load_config
from skyplan.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_default_camera_is_papers_sony():
    cam = SkyplanConfig().camera
    assert (cam.width_px, cam.height_px) == (9504, 6336)
    # d = GSD * f / pitch, and back
    d = cam.distance_for_gsd(0.001)
    assert d == pytest.approx(0.001 * 0.035 / (35.7e-3 / 9504))
    assert cam.gsd_at(d) == pytest.approx(0.001)


def test_default_yaml_matches_defaults():
    assert load_config(ROOT / "skyplan" / "presets" / "default.yaml") == SkyplanConfig()


@pytest.mark.parametrize("text, key", [
    ("planning: {gsd_mm: 3}\n", "planning.gsd_mm"),
    ("planning: {overlap_front: 1.0}\n", "planning.overlap_front"),
    ("camera: {width_px: 0}\n", "camera.width_px"),
    ("bogus: 1\n", "bogus"),
    ("fleet: {drones: [{id: A, airport: [0, 0, 0]}, {id: A, airport: [1, 0, 0]}]}\n", "fleet"),
])
def test_bad_config_names_key_and_file(tmp_path, text, key):
    f = tmp_path / "c.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_config(f)
    assert str(f) in str(ei.value) and key in str(ei.value)


def test_preset_and_override(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("preset: default\nplanning: {gsd_m: 0.002}\n")
    cfg = load_config(f)
    assert cfg.planning.gsd_m == 0.002 and cfg.planning.overlap_side == 0.7


def test_digest_tracks_sections():
    a, b = SkyplanConfig(), SkyplanConfig()
    b.planning.gsd_m = 0.002
    assert a.digest("camera") == b.digest("camera")
    assert a.digest("planning") != b.digest("planning")
