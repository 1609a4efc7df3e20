"""``[sweep] rare`` (jaxherd.sweep.rare): its settings refused in one line, and a sweep's rare
columns the same bits as ``jaxherd rare`` on the cell, after a SIGKILL mid-checkpoint too."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from jaxherd import cli, faults
from jaxherd.spec import SpecError, parse_spec
from jaxherd.splitting.run import RareReport, RareSettings
from jaxherd.sweep.rare import RARE_COLUMNS
from jaxherd.validate import ConfigError

ROOT = Path(__file__).resolve().parents[1]

# conftest's BREACHY cell (tests/test_splitting.py's breachy fixture: dt 0.2, 400 periods, beacons at
# 3 x the bound, seed 1, 16 lanes) written as a spec, so the programs are the ones that file compiles.
RARE = {"event": "breach", "particles": 16, "quantile": 0.1, "repeats": 2}
SPEC = """[sweep]
name = "rare-tiny"
episodes_per_cell = 4
seed = 1
scenario = "paper"
horizon = 400
dt = 0.2
lanes = 16
rare = {event = "breach", particles = 16, quantile = 0.1, repeats = 2}

[axes]
beacon_speed = [3.0]
"""


@pytest.mark.parametrize("table, word", [
    ({"event": "timeout"}, "event"), ({"particles": 1}, "particles"), ({"quantile": 1.5}, "quantile"),
    ({"quantile": 0.0}, "quantile"), ({"repeats": 0}, "repeats"),
    ({"max_levels": 5, "floor": 1e-7}, "cannot reach the event"), ({"mc_episodes": 0}, "mc_episodes"),
    ({"event": "contact", "score": "judgment"}, "score"), ({"particle": 100}, "particle: unknown key"),
    ({"method": "subset", "min_lineages": 0}, "min_lineages: the fewest"),
    ({"min_lineages": 10}, "min_lineages: only with method = 'subset'"),
])
def test_rare_settings_refused(table, word):
    with pytest.raises(ConfigError, match=word):
        RareSettings.from_table(table)


def _spec(rare, **sweep):
    return {"sweep": {"name": "r", "episodes_per_cell": 4, "scenario": "paper", "rare": rare, **sweep},
            "axes": {"beacon_speed": [3.0]}}


def test_rare_in_a_spec():
    spec = parse_spec(_spec(RARE))
    assert spec.rare == RareSettings(**RARE)
    assert spec.canonical()["rare"]["particles"] == 16
    assert parse_spec(_spec({**RARE, "repeats": 3})).hash != spec.hash
    with pytest.raises(SpecError, match=r"\[sweep\] rare\.quantile: must be in \(0, 1\)"):
        parse_spec(_spec({"quantile": 2.0}))
    with pytest.raises(SpecError, match="rare and adaptive"):
        parse_spec(_spec(RARE, adaptive={"threshold": 0.9}))
    sub = {**RARE, "method": "subset", "particles": 20}  # min_lineages at its default: the old hash
    assert "min_lineages" not in parse_spec(_spec(sub)).canonical()["rare"]
    thin = parse_spec(_spec({**sub, "min_lineages": 10}))
    assert thin.rare.subset().least_lineages == 2 and thin.hash != parse_spec(_spec(sub)).hash


def test_the_cli_passes_min_lineages_and_defaults_to_min_roots(tmp_path, monkeypatch, capsys):
    from jaxherd.splitting import run, subset

    seen = []

    def fake(*args, **kwargs):
        seen.append(kwargs["min_lineages"])
        return RareReport({}, [], [], {})

    monkeypatch.setattr(run, "rare", fake)
    monkeypatch.setattr(RareReport, "lines", lambda self: ["ok"])
    argv = ["rare", "paper", "--method", "subset", "--out", str(tmp_path / "r")]
    assert cli.main(argv + ["--min-lineages", "10"]) == 0 and cli.main(argv) == 0
    assert seen == [10, subset.MIN_ROOTS] and capsys.readouterr().out == "ok\nok\n"


def test_the_report_says_where_a_repeat_stopped_stuck():
    stratum = dict(strategy="paper", weight=1.0, method="subset", p_hat=1e-6, p_low=0.0, p_high=2e-5,
                   env_steps=10, levels=3.0, stops=["event", "stuck"], lineages=[[100, 20, 8], [100, 9, 2]])
    summary = dict(p_hat=1e-6, p_low=0.0, p_high=2e-5, env_steps=10, below=False, monte_carlo_strata=[])
    report = RareReport(summary, [stratum], [], dict(event="breach", method="subset"))
    assert report.lines()[-1] == ("paper: a repeat stopped stuck (the repeats' last levels descend from 8, 2 "
                                  "of level 0's samples): no below; the high end is at least its bound of "
                                  "reaching the level it stopped at")
    assert len(RareReport(summary, [dict(stratum, stops=["event"])], [], report.run).lines()) == 3


@pytest.mark.parametrize("rare, word", [('{event = "landing"}', "event"), ("{particles = 1}", "particles"),
                                        ('{max_levels = 3, floor = 1e-8}', "cannot reach")])
def test_cli_refuses_bad_rare_in_one_line(rare, word, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(SPEC.replace('{event = "breach", particles = 16, quantile = 0.1, repeats = 2}', rare))
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert word in err and err.count("\n") == 1


@pytest.mark.slow  # plans the sweep (7 s on a shared machine)
def test_cli_refuses_a_cell_with_nothing_to_split(tmp_path, capsys):
    path = tmp_path / "dash.toml"
    path.write_text(SPEC + 'strategy = ["dash"]\n')
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "no stratum can be split" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_sweep_rare_columns_are_jaxherd_rare_and_resume_after_sigkill(tmp_path, capsys):
    spec = tmp_path / "rare.toml"
    spec.write_text(SPEC)
    argv = ["sweep", str(spec), "--chunk-size", "4"]
    # Killed while writing the second repeat's first checkpoint (its roots'; the repeats run in
    # lockstep, so the first repeat's roots are checkpointed, its levels not yet).
    killed, marker = tmp_path / "killed", tmp_path / "once"
    env = dict(os.environ, **{faults.KILL_MID_WRITE_ENV: str(marker),
                              faults.KILL_MATCH_ENV: "paper_repeat0001.pkl"})
    proc = subprocess.run([sys.executable, "-m", "jaxherd.cli", *argv, "--out", str(killed), "--quiet"],
                          env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    cell = killed / "rare" / "cell-000000"
    assert marker.exists() and not (killed / "cells.parquet").exists()
    assert (cell / "checkpoints" / "paper_repeat0000.pkl").exists()
    assert not (cell / "checkpoints" / "paper_repeat0001.pkl").exists()

    assert cli.main([*argv, "--out", str(killed)]) == 0
    err = capsys.readouterr().err  # one progress line per level; repeat 0 resumed, repeat 1 rerun
    assert "rare: cell 0 paper: repeat 1 level 1:" in err and "rare: cell 0 paper: repeat 0 level 1:" in err
    table = pd.read_parquet(killed / "cells.parquet")
    assert set(RARE_COLUMNS) <= set(table.columns)

    # The same cell by jaxherd rare: the same episode keys, settings and bits.
    direct = tmp_path / "direct"
    assert cli.main(["rare", "paper", "--dt", "0.2", "--horizon", "400", "--set", "beacon_speed=3",
                     "--particles", "16", "--quantile", "0.1", "--repeats", "2", "--lanes", "16", "--seed",
                     "1", "--out", str(direct), "--quiet"]) == 0
    summary = json.loads((direct / "summary.json").read_text())["summary"]
    row = table.iloc[0]
    assert (row["p_hat"], row["p_low"], row["p_high"], row["rare_env_steps"], row["levels"]) == (
        summary["p_hat"], summary["p_low"], summary["p_high"], summary["env_steps"], summary["levels"])
    strata = json.loads((direct / "summary.json").read_text())["strata"]
    assert (cell / "failures.json").exists()
    assert json.loads((cell / "summary.json").read_text())["strata"] == strata
