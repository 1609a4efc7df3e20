"""Property test of the input boundary: generated specs and argument lists either
run (here: dry-run, the calibration stubbed) or exit 2 with one line naming the
key, never a traceback, never a written directory for a refused spec.

Nothing here compiles a simulation: a valid spec is only dry-run with
``jaxherd.sweep.estimate.calibrate`` (the one step of a dry run that runs a chunk) stubbed, and
the generated argument lists of ``run`` and ``sweep`` are all refused.
"""

import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxherd import cli
from jaxherd.spec import to_toml
from jaxherd.sweep import estimate

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

HUGE = st.integers(min_value=2**31, max_value=2**80)
WRONG = st.one_of(st.booleans(), st.text(max_size=8), st.just([]), st.just({}), st.just(math.nan),
                  st.just(math.inf), st.just(-math.inf))
BAD_INT = st.one_of(HUGE, st.integers(max_value=-1), WRONG, st.floats(allow_nan=False, allow_infinity=False))

VALID = {
    "sweep": {"episodes_per_cell": st.integers(1, 3), "seed": st.integers(0, 2**32 - 1),
              "horizon": st.integers(1, 2**24), "dt": st.floats(0.001, 0.1), "lanes": st.integers(1, 2**20),
              "specialise": st.booleans()},
    "axes": {"K_p": st.lists(st.floats(1.1, 3.0), min_size=1, max_size=2, unique=True),
             "alpha_hat": st.lists(st.floats(0.45, 0.9), min_size=1, max_size=2, unique=True)},
    "fixed": {"eps_P": st.floats(0.5, 2.0), "V_A": st.floats(0.5, 1.5), "N": st.integers(3, 8)},
}
BAD = {
    ("sweep", "episodes_per_cell"): st.one_of(BAD_INT, st.just(0)),
    ("sweep", "seed"): st.one_of(st.integers(2**32, 2**80), st.integers(max_value=-1), WRONG),
    ("sweep", "horizon"): st.one_of(st.integers(2**24 + 1, 2**80), st.integers(max_value=0), WRONG),
    ("sweep", "lanes"): st.one_of(st.integers(2**20 + 1, 2**80), st.integers(max_value=0), WRONG),
    ("sweep", "specialise"): st.one_of(st.integers(), st.text(max_size=8), st.just([]), st.floats()),
    # dt is bounded by eps_P / V_A, at most 2.0 / 0.5 = 4 s for the valid values above.
    ("sweep", "dt"): st.one_of(st.floats(4.5, 1e300), st.floats(max_value=0.0), WRONG),
    ("axes", "K_p"): st.one_of(st.just([]), st.fixed_dictionaries(
        {"start": st.just(1.1), "stop": st.just(3.0), "num": st.integers(100_001, 10**15)}),
        st.lists(WRONG, min_size=1, max_size=2)),
    ("axes", "alpha_hat"): st.lists(st.one_of(st.floats(1.0, 1e300), st.floats(max_value=0.0), WRONG),
                                    min_size=1, max_size=2),
    # Below dt V_A for every valid dt (>= 0.001) and V_A (>= 0.5): refused by the period bound.
    ("fixed", "eps_P"): st.one_of(st.floats(1e-9, 4e-4), st.floats(max_value=0.0), WRONG),
    ("fixed", "V_A"): st.one_of(st.floats(3.0, 1e300), st.floats(max_value=0.0), WRONG),
    ("fixed", "N"): st.one_of(st.integers(min_value=9, max_value=2**70), st.integers(max_value=2), WRONG),
    ("fixed", "bogus"): st.integers(),
}


@st.composite
def spec_dicts(draw):
    """A valid spec, and maybe one of its keys given a bad value: ``(dict, bad key or None)``."""
    raw = {section: {k: draw(v) for k, v in table.items() if draw(st.booleans())}
           for section, table in VALID.items()}
    raw["sweep"].setdefault("episodes_per_cell", 1)
    bad = draw(st.one_of(st.none(), st.sampled_from(sorted(BAD))))
    if bad is not None:
        raw[bad[0]].pop(bad[1], None)
        raw[bad[0]][bad[1]] = draw(BAD[bad])
    return raw, bad


def _run(argv, capsys):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(estimate, "calibrate", lambda plan, group: (1.0, 1e-6))
        code = cli.main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured


def _refused(code, captured, *names):
    assert code == 2
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxherd: error: "), captured.err
    assert any(name in lines[0] for name in names), lines[0]


@SETTINGS
@given(spec_dicts())
def test_a_generated_spec_dry_runs_or_is_refused_by_key(tmp_path_factory, capsys, case):
    raw, bad = case
    here = Path(tempfile.mkdtemp(dir=tmp_path_factory.getbasetemp()))
    path, out = here / "gen.toml", here / "out"
    path.write_text(to_toml(raw))
    code, captured = _run(["sweep", str(path), "--out", str(out), "--dry-run"], capsys)
    if bad is None:
        assert code == 0 and "estimated time" in captured.out, captured.err
    else:
        _refused(code, captured, bad[1])
        code, captured = _run(["sweep", str(path), "--out", str(out)], capsys)  # a real run: the same refusal
        _refused(code, captured, bad[1])
    assert not out.exists()


SPEC_FILES = st.one_of(
    st.just(b""),
    st.binary(max_size=64),
    st.builds(lambda junk: b'[sweep]\nepisodes_per_cell = 1\nname = "' + junk + b'"\n',
              st.binary(min_size=1, max_size=8).filter(lambda b: not _utf8(b))),
    st.just(b"[sweep]\nepisodes_per_cell = 1\nepisodes_per_cell = 2\n"),
    st.just(b"[sweep]\nepisodes_per_cell = 1\n[sweep]\nseed = 2\n"),
)


def _utf8(data: bytes) -> bool:
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


@SETTINGS
@given(SPEC_FILES)
def test_a_generated_spec_file_is_refused_in_one_line(tmp_path_factory, capsys, data):
    here = Path(tempfile.mkdtemp(dir=tmp_path_factory.getbasetemp()))
    path, out = here / "gen.toml", here / "out"
    path.write_bytes(data)
    code, captured = _run(["sweep", str(path), "--out", str(out)], capsys)
    # Random bytes are almost never a valid spec (one needs episodes_per_cell).
    _refused(code, captured, "invalid TOML", "not UTF-8", "episodes_per_cell", "unknown section", "must be")
    assert str(path) in captured.err and not out.exists()


INT_FLAGS = {"--seed": st.one_of(st.integers(min_value=2**32, max_value=2**80), st.integers(max_value=-1)),
             "--cell": st.one_of(HUGE, st.integers(max_value=-1)),
             "--episode": st.one_of(HUGE, st.integers(max_value=-1)),
             "--horizon": st.one_of(st.integers(2**24 + 1, 2**80), st.integers(max_value=0)),
             "--N": st.one_of(st.integers(min_value=9, max_value=2**70), st.integers(max_value=2))}
TEXT = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12)


@st.composite
def refused_argvs(draw):
    """``(argv, names one of which the error must contain)``: every one of them is refused."""
    command = draw(st.sampled_from(["run", "figure", "attack", "sweep"]))
    if command == "sweep":
        flag = draw(st.sampled_from(["--chunk-size", "--lanes", "--executor", "--out", "spec"]))
        too_big_or_small = st.one_of(st.integers(2**20 + 1, 2**80), st.integers(max_value=0), TEXT).map(str)
        value = {"--chunk-size": too_big_or_small, "--lanes": too_big_or_small,
                 "--executor": TEXT.filter(lambda t: t not in ("local", "ray")),
                 "--out": st.sampled_from(["/proc/nope", "/proc/x/y", "/dev/null/out"]),
                 "spec": st.just("/nonexistent/spec.toml")}[flag]
        value = draw(value)
        if flag == "spec":
            return ["sweep", value, "--out", "/proc/nope"], ["spec.toml"]
        args = ["sweep", "/nonexistent/spec.toml"] if flag != "--out" else ["sweep", "sweeps/smoke.toml"]
        return [*args, flag, value, *([] if flag == "--out" else ["--dry-run"])], [flag, "spec.toml"]
    flag = draw(st.sampled_from([*INT_FLAGS, "--dt", "--set", "--scenario"]))
    if flag in INT_FLAGS:
        value = draw(st.one_of(INT_FLAGS[flag].map(str), TEXT.filter(lambda t: not t.strip().lstrip("+-")
                                                                     .isdigit())))
    elif flag == "--dt":
        value = draw(st.one_of(st.floats(0.42, 1e300), st.floats(max_value=0.0), st.just(math.nan),
                               st.just(math.inf)).map(repr))
    elif flag == "--set":
        name = draw(st.sampled_from(["alpha_hat", "eps_P", "V_A", "bogus", ""]))
        bad = {"alpha_hat": st.floats(1.0, 1e300), "eps_P": st.floats(max_value=0.0),
               "V_A": st.floats(3.0, 1e300), "bogus": st.floats(0.1, 1.0), "": st.floats(0.1, 1.0)}[name]
        value = f"{name}={draw(st.one_of(bad.map(repr), TEXT.map(lambda t: t + '!')))}"
        return [command, "--set", value], ["--set", name or "unknown parameter"]
    else:
        value = draw(TEXT.filter(lambda t: t not in ("paper", "random")).map(lambda t: t + ".none"))
    return [command, flag, value], [flag, flag.lstrip("-")]


@SETTINGS
@given(refused_argvs())
def test_a_generated_bad_argument_list_is_refused_in_one_line(capsys, case):
    argv, names = case
    code, captured = _run(argv, capsys)
    _refused(code, captured, *names)
