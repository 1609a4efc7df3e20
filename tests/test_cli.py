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


def test_design_text_names_the_case(capsys):
    assert cli.main(["design", "--N", "6"]) == 0
    assert "Psi > lambda/2" in capsys.readouterr().out


def test_run_json_and_plot(tmp_path, capsys):
    png = tmp_path / "episode.png"
    assert cli.main(["run", "--scenario", "paper", "--seed", "0", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "success"
    assert 4 <= out["capture_time"] <= 10 and 50 <= out["escort_time"] <= 100
    assert out["min_J"] > 0
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
