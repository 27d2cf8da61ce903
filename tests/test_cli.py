from tests.util import run_cli


def test_init_and_errors(tmp_path):
    ws = tmp_path / "ws"
    assert run_cli("init", ws, check=True).returncode == 0
    assert (ws / "skyplan.yaml").exists()
    again = run_cli("init", ws)
    assert again.returncode != 0 and "already exists" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    bad = tmp_path / "bad.yaml"
    bad.write_text("drone: {speed_mps: -1}\n")
    r = run_cli("init", tmp_path / "ws2", "--config", bad)
    assert r.returncode != 0 and "drone.speed_mps" in r.stderr and str(bad) in r.stderr
    assert not (tmp_path / "ws2").exists()
