"""Bad input at the edges: huge sweeps plan in O(cells)."""

import time

from jaxherd import cli, sweep


def test_a_dry_run_of_10_12_episodes_answers_at_once_with_a_warning(tmp_path, monkeypatch, capsys):
    # The calibration compiles and times one chunk; stand in for it so only planning is measured.
    monkeypatch.setattr(sweep, "_calibrate", lambda plan, group: (10.0, 1e-3))
    spec = tmp_path / "huge.toml"
    spec.write_text("[sweep]\nepisodes_per_cell = 1000000000\n"
                    "[axes]\nK_p = {start = 1.1, stop = 3, num = 1000}\n")
    t0 = time.perf_counter()
    assert cli.main(["sweep", str(spec), "--dry-run", "--chunk-size", "512"]) == 0
    wall = time.perf_counter() - t0
    out = capsys.readouterr().out
    chunks = -(-10**12 // 512)
    assert "1000 cells x 1000000000 episodes = 1000000000000 episodes" in out
    assert f"{chunks} chunks of 512" in out
    # 10 s compile + 1e-3 s per period x 4000 periods per chunk
    days = (10.0 + chunks * 4.0) / 86400
    assert f"estimated time: {int(days)} d" in out
    assert "warning: the estimate exceeds a week" in out
    assert wall < 10, f"planning took {wall:.1f} s"


def test_a_short_dry_run_has_no_warning(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sweep, "_calibrate", lambda plan, group: (10.0, 1e-3))
    spec = tmp_path / "small.toml"
    spec.write_text("[sweep]\nepisodes_per_cell = 100\n")
    assert cli.main(["sweep", str(spec), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "estimated time: 14 s" in out and "warning" not in out
