"""Bad input at the edges: huge sweeps plan in O(cells), a Ray cluster that does
not answer is refused after a bounded wait, non-UTF-8 input is one line."""

import os
import socket
import subprocess
import sys
import time
import tracemalloc

import pytest

from jaxherd import cli, executors, sweep
from jaxherd.sweep import estimate


def test_a_dry_run_of_10_12_episodes_answers_at_once_with_a_warning(tmp_path, monkeypatch, capsys):
    # The calibration compiles and times one chunk; stand in for it so only planning is measured.
    monkeypatch.setattr(estimate, "calibrate", lambda plan, group: (10.0, 1e-3))
    spec = tmp_path / "huge.toml"
    spec.write_text("[sweep]\nepisodes_per_cell = 1000000000\n"
                    "[axes]\nK_p = {start = 1.1, stop = 3, num = 1000}\n")
    tracemalloc.start()  # planning in O(cells): no object per chunk (2e9 of them) or per episode
    try:
        assert cli.main(["sweep", str(spec), "--dry-run", "--chunk-size", "512"]) == 0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    out = capsys.readouterr().out
    chunks = -(-10**12 // 512)
    assert "1000 cells x 1000000000 episodes = 1000000000000 episodes" in out
    assert f"{chunks} chunks of 512" in out
    # 10 s compile + 1e-3 s per period x 4000 periods per chunk
    days = (10.0 + chunks * 4.0) / 86400
    assert f"estimated time: {int(days)} d" in out
    assert "warning: the estimate exceeds a week" in out
    assert peak < 64e6, f"planning allocated {peak / 1e6:.0f} MB at its peak"


def test_a_short_dry_run_has_no_warning(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(estimate, "calibrate", lambda plan, group: (10.0, 1e-3))
    spec = tmp_path / "small.toml"
    spec.write_text("[sweep]\nepisodes_per_cell = 100\n")
    assert cli.main(["sweep", str(spec), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "estimated time: 14 s" in out and "warning" not in out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_ray_address_nobody_answers_is_refused_after_a_bounded_wait(tmp_path, monkeypatch, capsys):
    pytest.importorskip("ray")
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 2.0)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    spec = tmp_path / "ok.toml"
    spec.write_text("[sweep]\nepisodes_per_cell = 1\nhorizon = 10\n")
    address = f"127.0.0.1:{_free_port()}"
    out = tmp_path / "out"
    t0 = time.perf_counter()
    argv = ["sweep", str(spec), "--out", str(out), "--executor", "ray", "--address", address, "--quiet"]
    assert cli.main(argv) == 2
    wall = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert err == (f"jaxherd: error: --executor ray: no Ray cluster answers at {address} (waited 2 s); "
                   f"{executors.FRESH_CLUSTER}\n")
    assert 2 <= wall < 30 and not out.exists()


def test_a_bad_ray_address_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    executor = executors.RayExecutor(address="nowhere", connect_timeout=1)
    message = "--address: must be HOST:PORT, ray://HOST:PORT, auto or local"
    with pytest.raises(executors.ExecutorError, match=message):
        sweep.run_sweep({"sweep": {"episodes_per_cell": 1, "horizon": 10}}, tmp_path / "o", executor=executor)
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_non_utf8_arguments_from_the_console_script_are_one_line(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_bytes(b'[sweep]\nepisodes_per_cell = 1\nname = "\xff\xfe"\n')
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    for argv, message in [([b"run", b"--seed", b"\xff\xfe"], "argument --seed: invalid int value"),
                          ([b"sweep", os.fsencode(spec), b"--dry-run"], "invalid TOML: not UTF-8 text")]:
        proc = subprocess.run([sys.executable, "-m", "jaxherd.cli", *argv], capture_output=True, env=env)
        err = proc.stderr.decode("utf-8", "backslashreplace")
        assert proc.returncode == 2 and err.count("\n") == 1 and message in err, err
