import json
import subprocess
import sys

import pytest

from jaxherd import cli


@pytest.mark.parametrize("argv, name", [
    (["design", "--alpha-hat", "1.2"], "alpha_hat"),
    (["design", "--alpha-hat", "0"], "alpha_hat"),
    (["design", "--V-A", "3.0"], "V_A"),
    (["design", "--N", "2"], "N"),
    (["design", "--eps-P", "-0.5"], "eps_P"),
    (["run", "--set", "r_P=0"], "r_P"),
    (["run", "--set", "agent_radius=-1"], "agent_radius"),
    (["run", "--set", "R_e=0"], "R_e"),
    (["run", "--set", "bogus=1"], "bogus"),
    (["run", "--scenario", "nowhere"], "--scenario"),
    (["run", "--set", "alpha_hat"], "--set"),
    (["run", "--horizon", "0"], "horizon"),
    (["run", "--dt", "-1"], "dt"),
])
def test_bad_arguments_one_line_exit_2(argv, name, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert name in err and "Traceback" not in err


def test_bad_argument_from_the_console_script_has_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "jaxherd.cli", "design", "--alpha-hat", "1.5"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "jaxherd: error: alpha_hat: must be in (0, 1), got 1.5"


INTERNAL_FAILURE = """
import sys
import jaxherd.design
def broken(*args, **kwargs):
    raise ValueError("internal: a bug, not a usage error")
jaxherd.design.design_report = broken
sys.argv = ["jaxherd", "design"]
from jaxherd import cli
cli.entry()
"""


def test_an_internal_error_shows_its_traceback_and_exits_1():
    # A plain ValueError from inside is a bug: only usage errors are one line with exit code 2.
    proc = subprocess.run([sys.executable, "-c", INTERNAL_FAILURE], capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.startswith("Traceback (most recent call last):")
    assert "in cmd_design" in proc.stderr
    assert proc.stderr.rstrip().endswith("ValueError: internal: a bug, not a usage error")
    assert "jaxherd: error" not in proc.stderr


def test_a_configuration_error_is_one_line_exit_2(monkeypatch, capsys):
    import jaxherd.design
    from jaxherd.validate import ConfigError

    def refused(*args, **kwargs):
        raise ConfigError("K_p: refused here")

    monkeypatch.setattr(jaxherd.design, "design_report", refused)
    assert cli.main(["design"]) == 2
    assert capsys.readouterr().err == "jaxherd: error: K_p: refused here\n"


def test_design_text_names_the_case(capsys):
    assert cli.main(["design", "--N", "6"]) == 0
    assert "Psi > lambda/2" in capsys.readouterr().out


@pytest.mark.slow
def test_run_json_and_plot(tmp_path, capsys):
    png = tmp_path / "episode.png"
    assert cli.main(["run", "--scenario", "paper", "--seed", "0", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "success"
    assert out["capture_time"] == pytest.approx(6.05, abs=1e-5)
    assert out["escort_time"] == pytest.approx(69.45, abs=0.1 + 1e-4)  # a period either way by CPU (test_sim)
    assert out["min_J"] > 0
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv, message", [
    (["run", "--seed", "99999999999"], "--seed: must be an integer in [0, 4294967295]"),
    (["run", "--cell", "-3"], "--cell: must be an integer in [0, 2147483647]"),
    (["run", "--episode", "5000000000"], "--episode: must be an integer in [0, 2147483647]"),
    (["run", "--horizon", "99999999999"], "--horizon: must be an integer in [1, 16777216]"),
    (["run", "--horizon", "16777217"], "--horizon: must be an integer in [1, 16777216]"),
    (["run", "--N", "9"], "N: must be an integer in [3, 8]"),
    (["run", "--dt", "1e9"], "dt: must be at most eps_P / V_A = 0.4167 s"),
    (["run", "--dt", "0.42"], "dt: must be at most eps_P / V_A = 0.4167 s"),
    (["run", "--dt", "nan"], "--dt: must be a finite number of seconds > 0, got nan"),
    (["run", "--dt", "inf"], "--dt: must be a finite number of seconds > 0, got inf"),
    (["run", "--set", "eps_P=0.05"], "dt: must be at most eps_P / V_A = 0.04167 s"),
    (["figure", "--seed", "-1"], "--seed: must be an integer in [0, 4294967295]"),
    (["attack", "--episode", "-1"], "--episode: must be an integer in [0, 2147483647]"),
    (["attack", "--search-seed", "4294967296"], "--search-seed: must be an integer in [0, 4294967295]"),
    (["attack", "--restarts", "0"], "restarts: must be an integer >= 1, got 0"),
    (["sweep", "sweeps/smoke.toml", "--dry-run", "--lanes", "0"],
     "--lanes: must be an integer in [1, 1048576]"),
    (["sweep", "sweeps/smoke.toml", "--out", "nowhere://x"], "--out nowhere://x: not a URL pyarrow can open"),
])
def test_integers_and_the_period_are_bounded_one_line_exit_2(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("jaxherd: error: ") and message in err


@pytest.mark.parametrize("out", ["/proc/nope", "/proc/nope/deeper", "{spec}/below_a_file"])
def test_an_impossible_out_is_one_line_exit_2_before_any_work(out, tmp_path, capsys, monkeypatch):
    from jaxherd.sweep import run

    spec = tmp_path / "ok.toml"
    spec.write_text("[sweep]\nepisodes_per_cell = 1\nhorizon = 10\n")
    monkeypatch.setattr(run, "plan_sweep", None)  # planning is work: it must not be reached
    out = out.format(spec=spec)
    assert cli.main(["sweep", str(spec), "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"jaxherd: error: --out {out}: cannot create a directory")
    assert not list(tmp_path.glob(".jaxherd-probe-*"))


IMPOSSIBLE_FILES = ["/proc/nope.png", "/nonexistent/dir/x.png", "{tmp}/a_file/below.png", "{tmp}/a_dir.png"]


@pytest.mark.parametrize("out", IMPOSSIBLE_FILES)
def test_an_impossible_plot_is_one_line_exit_2_before_the_episode(out, tmp_path, capsys, monkeypatch):
    (tmp_path / "a_file").write_text("")
    (tmp_path / "a_dir.png").mkdir()
    monkeypatch.setattr(cli, "_episode", None)  # simulating is work: it must not be reached
    out = out.format(tmp=tmp_path)
    assert cli.main(["run", "--plot", out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"jaxherd: error: --plot {out}: cannot write a file there (")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir.png", "a_file"]  # the probe left nothing


@pytest.mark.parametrize("out", IMPOSSIBLE_FILES)
def test_an_impossible_heatmap_out_is_one_line_exit_2_before_drawing(out, tmp_path, capsys, monkeypatch):
    import pandas as pd

    from jaxherd import plots

    (tmp_path / "a_file").write_text("")
    (tmp_path / "a_dir.png").mkdir()
    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    pd.DataFrame({"alpha_hat": [0.5, 0.6], "K_p": [2.0, 2.0], "n": [4, 4], "successes": [1, 3]}).to_parquet(
        sweep_dir / "cells.parquet")
    monkeypatch.setattr(plots, "aggregate_cells", None)  # drawing is work: it must not be reached
    out = out.format(tmp=tmp_path)
    assert cli.main(["heatmap", str(sweep_dir), "--x", "alpha_hat", "--y", "K_p", "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"jaxherd: error: --out {out}: cannot write a file there (")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir.png", "a_file", "sweep"]
    assert sorted(p.name for p in sweep_dir.iterdir()) == ["cells.parquet"]


def test_library_words_become_flags():
    from jaxherd.validate import ConfigError

    err = ConfigError("out_dir /data/lanes x: was run with 8 lanes, this run uses 64; resume with lanes=8 "
                      "or pass overwrite=True", ("out_dir", "lanes", "overwrite", "specialise"))
    # The path's "lanes" and the message's own "8 lanes" are not arguments: only the subject and name=value.
    assert cli.flag_words(err, cli.SWEEP_FLAGS) == (
        "--out /data/lanes x: was run with 8 lanes, this run uses 64; resume with --lanes 8 or pass "
        "--overwrite")
    # overwrite is not among the error's arguments: its words stay the library's.
    err = ConfigError("out_dir d: resume with specialise=False or overwrite=True", ("out_dir", "specialise"))
    assert cli.flag_words(err, cli.SWEEP_FLAGS) == "--out d: resume with --no-specialise or overwrite=True"
    err = ConfigError("x, y and facet must be different fields", ("x", "y", "facet"))
    assert cli.flag_words(err, cli.HEATMAP_FLAGS) == "--x, --y and --facet must be different fields"
    assert cli.flag_words(err, {}) == str(err)  # another command's flags: the library's words stay
    assert cli.flag_words(ConfigError("cells: d has no cells.parquet", ("cells",)), cli.HEATMAP_FLAGS) == (
        "heatmap: d has no cells.parquet")


def test_a_writable_out_is_probed_without_a_trace(tmp_path):
    from jaxherd import io

    io.probe_directory(tmp_path / "a" / "b")
    io.probe_directory(tmp_path)
    io.probe_file(tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []
