"""The catch-all of issue 11 (item 7): generated scenario overrides, flag values and log lines
for every subcommand end in exit 0, 1, 2 or 3, never in a traceback, and what is written is
strict JSON (no NaN, no Infinity).  The strategies are hostile on purpose (non-finite, huge,
tiny, negative, wrong types, shapes); they are not tuned to what dphil accepts.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from dphil.cli.main import main
from dphil.config import to_dict
from dphil.scenario import load_scenario

#: one run per example, a few ms of simulated time: the examples are cheap
RUN = ["--duration", "0.05", "--no-plots", "-q"]
#: examples per test; DPHIL_ROBUSTNESS_EXAMPLES=1000 for a long hunt
EXAMPLES = int(os.environ.get("DPHIL_ROBUSTNESS_EXAMPLES", "25"))
SETTINGS = settings(max_examples=EXAMPLES,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


def _leaves(d: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key, value in d.items():
        if isinstance(value, dict):
            out += _leaves(value, f"{prefix}{key}.")
        else:
            out.append(prefix + key)
    return out


#: every key of every section of the paper scenario (events and thrusters included)
KEYS = sorted({*_leaves(to_dict(load_scenario("paper"))), "events", "thrusters"} - {"name"})

HOSTILE_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "-0.0", "1e308", "-1e308", "1e-300",
                   "2.5", "7", "100000000", "4294967296"]
HOSTILE_VALUES = st.one_of(
    st.sampled_from([*HOSTILE_NUMBERS, "true", '"x"', '""', "[]", "[1]", "[nan, nan, nan]",
                     "[1e308, 0, 0]", "{}", '[{kind = "squall"}]', "[[1, 2], [3]]"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-2**70, max_value=2**70).map(str),
    st.lists(st.sampled_from(HOSTILE_NUMBERS), min_size=1, max_size=8).map(
        lambda xs: "[" + ", ".join(xs) + "]"),
)


def _strict(path: Path) -> None:
    """``path`` parses as JSON without any NaN or Infinity."""

    def refuse(const: str) -> None:
        raise AssertionError(f"{path.name} holds {const}")

    json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def _rc(argv: list[str], capsys: Any, hypothesis_event: bool = True) -> int:
    """Exit status of ``dphil ARGV`` (argparse's usage errors included); no traceback."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse: a flag it cannot parse
        rc = exc.code if isinstance(exc.code, int) else 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert rc in (0, 1, 2, 3), (rc, err)
    if hypothesis_event:
        event(f"exit {rc}")
    return rc


@SETTINGS
@given(key=st.sampled_from(KEYS), value=HOSTILE_VALUES)
@example(key="ship.y_vr", value="1.3638125959280298e+25")  # cos(inf) inside an RK4 stage
def test_any_override_of_any_key_is_run_or_refused(key, value, tmp_path_factory, capsys):
    out = tmp_path_factory.mktemp("set")
    rc = _rc(["simulate", *RUN, "--no-bus-log", "--out", str(out), "--set", f"{key}={value}"],
             capsys)
    if rc == 0:
        _strict(out / "summary.json")


#: every key gets each of these in the slow exhaustive test (the extremes a random draw of the
#: test above may or may not reach: denormals, near the largest double, huge integers)
EXHAUSTIVE_VALUES = [*HOSTILE_NUMBERS, "true", '"x"', "[]", "[1]", "[nan, nan, nan]",
                     "[1e308, 0, 0]", "{}", "[0, 0, 0]", "[-1, -1, -1]", "1e-310", "-5e-324",
                     "5e-324", "1e-12", "1e30", "-1e30", "1e200", "-1e200", "4.7e307",
                     "1180591620717411303424", "[1e308, 1e308, 1e308]", "[-1e200, 0, 0]",
                     "[1e308, 1e308, 1e308, 1e308, 1e308, 1e308, 1e308]"]


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")  # an overflow is a second line too
@pytest.mark.parametrize("key", KEYS)
def test_every_key_with_every_extreme_is_run_or_refused(key, tmp_path, capsys):
    """Not a sample: each key with each of EXHAUSTIVE_VALUES, and no numpy overflow warning
    on the way (before their bounds, 20 ship, wind, wave, observer and controller keys gave
    a math domain error or an overflow)."""
    for value in EXHAUSTIVE_VALUES:
        rc = _rc(["simulate", *RUN, "--no-bus-log", "--out", str(tmp_path), "--set",
                  f"{key}={value}"], capsys, hypothesis_event=False)
        if rc == 0:
            _strict(tmp_path / "summary.json")


NUMBERS = st.sampled_from([*HOSTILE_NUMBERS, "abc", "", "0x10", "1_000", "0.02", "--"])
#: (subcommand and what it needs, flag) for every numeric or free-form flag of the run commands
FLAGS = [
    (["simulate", *RUN, "--no-bus-log"], "--seed"),
    (["simulate", *RUN, "--no-bus-log", "--trigger", "periodic"], "--period"),
    (["simulate", "--no-plots", "-q", "--no-bus-log"], "--duration"),
    (["compare", "--no-plots", "-q"], "--duration"),
    (["hil", *RUN], "--seed"),
    (["hil", *RUN], "--timeout"),
    (["hil", *RUN], "-b"),
    (["hil", *RUN], "--fault-seed"),
    (["hil", *RUN, "--trigger", "periodic"], "--period"),
    (["hil", "--no-plots", "-q"], "--duration"),
]


@SETTINGS
@given(case=st.sampled_from(FLAGS), value=NUMBERS)
def test_any_flag_value_is_run_or_refused(case, value, tmp_path_factory, capsys):
    (command, flag) = case
    if flag == "--duration" and value not in ("0.02", "1e-300") and _finite_positive(value):
        value = "0.02"  # a valid duration that is long would only make the test slow
    out = tmp_path_factory.mktemp("flag")
    rc = _rc([*command, "--out", str(out), f"{flag}={value}"], capsys)
    written = sorted(out.rglob("*.json"))
    assert rc != 0 or written  # a run that succeeded wrote its summary
    for path in written:
        _strict(path)


def _finite_positive(text: str) -> bool:
    try:
        x = float(text)
    except ValueError:
        return False
    return 0.0 < x < float("inf")


@SETTINGS
@given(flag=st.sampled_from(["-b", "--window", "--data-bitrate"]), value=NUMBERS)
def test_any_busload_flag_value_is_run_or_refused(flag, value, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("bl")
    log = tmp / "a.log"
    log.write_text("(1.000000) vcan0 123#11223344\n(1.010000) vcan0 12345678#\n")
    rc = _rc(["busload", str(log), "-q", "--json", str(tmp / "b.json"), f"{flag}={value}"],
             capsys)
    if rc in (0, 3):
        _strict(tmp / "b.json")


FRAGMENTS = st.sampled_from([
    "(1.000000)", "(1e308)", "(-1e308)", "(nan)", "(inf)", "(0.5)", "()", "(", "1.0",
    " vcan0 ", " can0 ", "\t", " ", "123", "7FF", "800", "1FFFFFFF", "20000001", "40000123",
    "#", "##", "##1", "##F", "R", "R8", "R8_F", "_9", "_F", "_Z", "11223344", "1122334455667788",
    "00" * 64, "G1", "\r", "\x00", "\xff", "é", "#1122_9",
])
VALID = st.builds(
    lambda t, ext, arb, data: f"({t:.6f}) vcan0 {arb:08X}#{data.hex()}" if ext
    else f"({t:.6f}) vcan0 {arb & 0x7FF:03X}#{data.hex()}",
    st.floats(0.0, 1e6), st.booleans(), st.integers(0, 0x1FFFFFFF), st.binary(max_size=8))
LINES = st.lists(st.one_of(VALID, st.lists(FRAGMENTS, min_size=1, max_size=8).map("".join)),
                 min_size=0, max_size=30)


@SETTINGS
@given(lines=LINES)
def test_any_log_lines_are_analysed_or_refused(lines, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("log")
    log = tmp / "x.log"
    log.write_bytes("\n".join(lines).encode("utf-8", "surrogateescape"))
    out = tmp / "x.json"
    rc = _rc(["busload", str(log), "-q", "--dbc", "--json", str(out)], capsys)
    if out.exists():
        _strict(out)
    assert rc != 0 or out.exists()


@settings(max_examples=10, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(args=st.lists(st.sampled_from(["paper", "--help-me", "-", "..", "/", "a b", "\x00x",
                                      "nonexistent-dir", "."]), min_size=1, max_size=2))
def test_report_of_anything_is_written_or_refused(args, capsys):
    _rc(["report", *args], capsys)


SUMMARIES = st.one_of(
    st.sampled_from(["{", "[1, 2]", "{}", "null", '{"scenario": 3}', "\ufeff{}", "NaN"]),
    st.dictionaries(st.sampled_from(["scenario", "trigger", "seed", "duration_s", "metrics",
                                     "channels", "frames", "bounded", "faults"]),
                    st.one_of(st.none(), st.integers(), st.text(max_size=3),
                              st.lists(st.integers(), max_size=2),
                              st.dictionaries(st.text(max_size=3), st.integers(), max_size=2)),
                    max_size=9).map(json.dumps),
)


@SETTINGS
@given(text=SUMMARIES)
def test_report_of_a_damaged_summary_is_refused(text, tmp_path_factory, capsys):
    run_dir = tmp_path_factory.mktemp("rep")
    (run_dir / "summary.json").write_text(text, encoding="utf-8")
    _rc(["report", str(run_dir), "-q"], capsys)


def _deep(kind: str) -> str:
    """An input nested 1000 deep (Python's parsers recurse: a RecursionError traceback)."""
    if kind == "toml-tables":
        text = "b=1"
        for _ in range(1000):
            text = "b={" + text + "}"
        return text
    return "a=" + "[" * 1000 + "]" * 1000 if kind == "toml" else "[" * 1000 + "]" * 1000


@pytest.mark.parametrize("where,kind", [("scenario.toml", "toml"), ("scenario.toml",
                                                                     "toml-tables"),
                                        ("scenario.json", "json"), ("override", "json"),
                                        ("summary.json", "json"), ("mapping.toml", "toml")])
def test_inputs_nested_too_deeply_are_one_line(where, kind, tmp_path, capsys):
    from dphil.cli.main import main

    text = _deep(kind)
    path = tmp_path / where
    path.write_text(text)
    if where == "override":
        argv = ["simulate", "--set", f"run.dt_s={text}", "--out", str(tmp_path)]
    elif where == "summary.json":
        argv = ["report", str(tmp_path)]
    elif where == "mapping.toml":
        dbc = Path(__file__).resolve().parents[2] / "examples" / "realbus" / "thrusters.dbc"
        argv = ["controller", "-i", "virtual", "-c", "deep", "--dbc", str(dbc), "--mapping",
                str(path)]
    else:
        argv = ["simulate", "--scenario", str(path), "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("nested too deeply" in err[0] or "recursion" in err[0]), err
