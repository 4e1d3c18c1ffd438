"""Every bad scenario file, --set value or flag is one line on stderr, exit code 2, no traceback:
the message names the file (if any), the dotted key or the flag, the value and what is allowed."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from dphil.cli.main import main
from dphil.config import ConfigError, FieldError
from dphil.control.backstepping import ControllerParams
from dphil.control.observer import ObserverParams
from dphil.control.triggers import TriggerParams
from dphil.model.environment import CurrentParams, WaveParams, WindParams
from dphil.model.ship import ShipParams
from dphil.model.thrusters import ThrusterParams
from dphil.scenario import (
    MAX_STEPS,
    ProtocolParams,
    RunParams,
    WatchdogParams,
    load_scenario,
)


def _run(argv: list[str], tmp_path, capsys) -> str:
    """Run the CLI; assert exit code 2 and one line of stderr without a traceback."""
    rc = main([*argv, "--out", str(tmp_path / "out"), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    return err


# --set KEY=VALUE -> (the dotted key and value the message names, a piece of what is allowed)
BAD_SETS = [
    ("run.dt_s=100", "run.dt_s = 100.0", "[0.0001, 1] s"),
    ("run.dt_s=1e-9", "run.dt_s = 1e-09", "[0.0001, 1] s"),
    ("run.dt_s=30", "run.dt_s = 30.0", "[0.0001, 1] s"),
    ("run.dt_s=0.5", "run.dt_s = 0.5", "eq. (12)"),  # observer Euler step diverges
    ("run.dt_s=0.3", "run.dt_s = 0.3", "eq. (33)"),  # lambda-hat Euler step diverges
    ("run.dt_s=nan", "run.dt_s = nan", "finite"),
    ("run.duration_s=inf", "run.duration_s = inf", "finite"),
    ("run.duration_s=1e12", "run.duration_s = 1000000000000.0",
     f"{MAX_STEPS:,} steps"),
    ("run.duration_s=0.01", "run.dt_s = 0.01", "at least 2"),
    ("run.seed=-1", "run.seed = -1", "2**32"),
    ("run.seed=4294967296", "run.seed = 4294967296", "2**32"),
    ("run.eta_d=[1e308,0,0]", "run.eta_d = [1e+308, 0.0, 0.0]", "1e+06 m"),
    ("run.eta0=[0,-2e6,0]", "run.eta0 = [0.0, -2000000.0, 0.0]", "1e+06 m"),
    ("run.eta_d=[0,0,1e9]", "run.eta_d = [0.0, 0.0, 1000000000.0]", "360 deg"),
    ("run.nu0=[1e3,0,0]", "run.nu0 = [1000.0, 0.0, 0.0]", "50 m/s"),
    ("observer.width=0", "observer.width = 0.0", "in [1e-06, 1e6]"),
    ("observer.nodes=0", "observer.nodes = 0", "[1, 10000]"),
    ("observer.nodes=100000", "observer.nodes = 100000", "[1, 10000]"),
    ("observer.c=[0,5,5]", "observer.c = [0.0, 5.0, 5.0]", "> 0"),
    ("observer.c=[500,5,5]", "run.dt_s = 0.01", "observer.c[0] = 500"),
    ("ship.mass_kg=-1", "ship.mass_kg = -1.0", "<= 1e+09 kg"),
    ("ship.mass_kg=0", "ship.mass_kg = 0.0", "<= 1e+09 kg"),
    ("ship.mass_kg=1e308", "ship.mass_kg = 1e+308", "<= 1e+09 kg"),
    ("ship.x_udot=1e7", "ship.x_udot = 10000000.0", "positive definite"),
    ("controller.k_v=[-1,0.2,0.2]", "controller.k_v = [-1.0, 0.2, 0.2]", ">= 0"),
    ("controller.lambda_v_ref_mps=0", "controller.lambda_v_ref_mps = 0.0", "[1e-06, 1000] m/s"),
    ("controller.lambda_v_ref_mps=1e308", "controller.lambda_v_ref_mps = 1e+308",
     "[1e-06, 1000] m/s"),
    ("environment.wind.coefficients.cd_t=0", "environment.wind.coefficients.cd_t = 0.0",
     "(0, 10] (it divides)"),
    ("environment.wind.coefficients.delta=5", "environment.wind.coefficients.delta = 5.0",
     "[0, 1]"),
    ("protocol.measurement_period_s=0", "protocol.measurement_period_s = 0.0", "(0, 1e+06] s"),
    ("protocol.feedback_period_s=0", "protocol.feedback_period_s = 0.0", "(0, 1e+06] s"),
    ("protocol.heartbeat_period_s=-1", "protocol.heartbeat_period_s = -1.0", "(0, 1e+06] s"),
    ("watchdog.thrust_timeout_s=1e308", "watchdog.thrust_timeout_s = 1e+308", "(0, 1e+06] s"),
    ("watchdog.feedback_timeout_s=0", "watchdog.feedback_timeout_s = 0.0", "(0, 1e+06] s"),
    ("trigger.omega_dot_filter_s=0", "trigger.omega_dot_filter_s = 0.0", "> 0 s"),
    ("trigger.period_s=-1", "trigger.period_s = -1.0", "> 0 s"),
    ("environment.waves.tp_s=-1", "environment.waves.tp_s = -1.0", "NORSOK"),
    ("environment.waves.tp_s=1e-6", "environment.waves.tp_s = 1e-06", "modelled band"),
    ("environment.waves.n_components=100000000",
     "environment.waves.n_components = 100000000", "[1, 10000]"),
    ("environment.wind.n_components=0", "environment.wind.n_components = 0", "[1, 10000]"),
    ("environment.waves.hs_m=nan", "environment.waves.hs_m = nan", "finite"),
    ("environment.wind.f_max_hz=inf", "environment.wind.f_max_hz = inf", "finite"),
    ("environment.current.speed_mps=-1", "environment.current.speed_mps = -1.0", ">= 0"),
]


@pytest.mark.parametrize(("override", "named", "allowed"), BAD_SETS,
                         ids=[b[0] for b in BAD_SETS])
def test_bad_set_is_one_line_naming_file_key_value(override, named, allowed, tmp_path, capsys):
    err = _run(["simulate", "--duration", "1", "--set", override], tmp_path, capsys)
    assert err.startswith("dphil simulate: ")
    assert "paper.toml: " + named + ":" in err, err
    assert allowed in err, err


def test_set_names_the_flag_that_gave_the_value():
    with pytest.raises(ConfigError, match=r"\(from --set run\.dt_s=100\)$"):
        load_scenario("paper", ["run.dt_s=100"])
    with pytest.raises(ConfigError) as info:  # a cross-check names the gain, not a --set dt
        load_scenario("paper", ["observer.c=[500,5,5]"])
    assert "observer.c[0] = 500" in str(info.value) and "from --set" not in str(info.value)


# flags -> (the flag and value named, a piece of what is allowed)
BAD_FLAGS = [
    (["--seed", "-1"], "--seed -1", "2**32"),
    (["--seed", "4294967296"], "--seed 4294967296", "2**32"),
    (["--duration", "nan"], "--duration nan", "finite"),
    (["--duration", "inf"], "--duration inf", "finite"),
    (["--duration", "-3"], "--duration -3", "> 0"),
    (["--duration", "1e12"], "--duration 1e+12", f"{MAX_STEPS:,} steps"),
    (["--duration", "0.01"], "--duration 0.01", "at least 2"),
]


@pytest.mark.parametrize("command", ["simulate", "compare"])
@pytest.mark.parametrize(("argv", "named", "allowed"), BAD_FLAGS,
                         ids=[" ".join(b[0]) for b in BAD_FLAGS])
def test_bad_flag_is_one_line_naming_it(command, argv, named, allowed, tmp_path, capsys):
    err = _run([command, *argv], tmp_path, capsys)
    assert err.startswith(f"dphil {command}: {named}: "), err
    assert allowed in err, err


@pytest.mark.parametrize(("argv", "named"), [
    (["--trigger", "self", "--period", "1"], "--period 1: applies only to --trigger periodic"),
    (["--trigger", "periodic", "--period", "0"], "--period 0: must be a finite"),
    (["--trigger", "periodic", "--period", "nan"], "--period nan: must be a finite"),
    (["--trigger", "periodic", "--period", "inf"], "--period inf: must be a finite"),
])
def test_bad_period(argv, named, tmp_path, capsys):
    err = _run(["simulate", "--duration", "1", *argv], tmp_path, capsys)
    assert named in err, err


@pytest.mark.parametrize(("argv", "named"), [
    (["--seeds", "-1"], "--seeds -1: "),
    (["--duration", "nan"], "--duration nan: "),
    (["--duration", "0.01"], "--duration 0.01: run.dt_s = 0.01"),
    (["--workers", "0"], "--workers 0: "),
    (["--set", "run.dt_s=100"], "run.dt_s = 100.0"),
])
def test_bad_sweep_flags(argv, named, tmp_path, capsys):
    rc = main(["sweep", *argv, "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and named in err, err


def _files(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "K\xf8benhavn"\n'.encode("latin-1"))
    lst = tmp_path / "list.json"
    lst.write_text("[1, 2]\n")
    num = tmp_path / "num.json"
    num.write_text("42\n")
    d = tmp_path / "dir.toml"
    d.mkdir()
    return {
        "non-utf8": (bad, "not UTF-8 text (byte 0xf8 at offset 9, line 1)"),
        "json-list": (lst, "the top level must be a JSON object"),
        "json-number": (num, "got a JSON number"),
        "directory": (d, "is a directory, not a scenario file"),
        "missing": (tmp_path / "nope.toml", "does not exist"),
    }


@pytest.mark.parametrize("case", ["non-utf8", "json-list", "json-number", "directory", "missing"])
def test_bad_scenario_file(case, tmp_path, capsys):
    path, what = _files(tmp_path)[case]
    err = _run(["simulate", "--scenario", str(path), "--duration", "1"], tmp_path, capsys)
    assert str(path) in err and what in err, err


def test_scenario_directory_without_suffix(tmp_path, capsys):
    err = _run(["simulate", "--scenario", str(tmp_path), "--duration", "1"], tmp_path, capsys)
    assert "is a directory" in err


def test_bad_value_inside_a_file_names_file_and_key(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('extends = "paper"\n[observer]\nwidth = 0.0\n')
    with pytest.raises(ConfigError,
                       match=r"s\.toml: observer\.width = 0\.0: must be in \[1e-06, 1e6\] "):
        load_scenario(str(p))
    p.write_text('extends = "paper"\n[run]\ndt_s = nan\n')
    with pytest.raises(ConfigError, match=r"s\.toml: run\.dt_s = nan: must be a finite number$"):
        load_scenario(str(p))


# The same checks hold when the dataclasses are built in Python (no file, no _convert):
# NaN and inf are refused by every check, and the error names the field.
PY_CASES = [
    (RunParams, {"duration_s": math.nan}, "duration_s"),
    (RunParams, {"dt_s": math.inf}, "dt_s"),
    (RunParams, {"seed": -1}, "seed"),
    (RunParams, {"eta_d": (math.nan, 0.0, 0.0)}, "eta_d"),
    (ProtocolParams, {"heartbeat_period_s": 0.0}, "heartbeat_period_s"),
    (WatchdogParams, {"failsafe_hold_s": math.nan}, "failsafe_hold_s"),
    (ShipParams, {"mass_kg": math.inf}, "mass_kg"),
    (ShipParams, {"iz_minus_nrdot": -1.0}, "iz_minus_nrdot"),
    (ObserverParams, {"width": math.nan}, "width"),
    (ObserverParams, {"k2_per_s2": (4.0, -1.0, 4.0)}, "k2_per_s2"),
    (ControllerParams, {"k_eta": (0.05, math.inf, 0.05)}, "k_eta"),
    (ControllerParams, {"chi1": (0.0, 2.0, 2.0)}, "chi1"),
    (TriggerParams, {"d": (math.nan,) * 7}, "d"),
    (WindParams, {"mean_speed_mps": -1.0}, "mean_speed_mps"),
    (WaveParams, {"tp_s": math.nan}, "tp_s"),
    (WaveParams, {"hs_m": 40.0}, "hs_m"),  # NORSOK Tp 22.7 s, outside the band
    (CurrentParams, {"speed_mps": math.nan}, "speed_mps"),
]


@pytest.mark.parametrize(("cls", "kw", "key"), PY_CASES,
                         ids=[f"{c.__name__}-{k}" for c, _, k in PY_CASES])
def test_params_refuse_bad_values_in_python(cls, kw, key):
    with pytest.raises(FieldError) as info:
        cls(**kw)
    assert info.value.key == key and str(info.value).startswith(f"{key} = ")


def test_thruster_errors_name_the_thruster():
    with pytest.raises(FieldError, match=r"kappa_n = -1\.0: must be > 0 N \(thruster 'a'\)"):
        ThrusterParams("a", "main", 0.0, 0.0, -1.0)
    with pytest.raises(FieldError, match="pitch_rate_per_s"):
        ThrusterParams("a", "main", 0.0, 0.0, 1.0, pitch_rate_per_s=-0.1)
    with pytest.raises(ConfigError, match=r"paper\.toml: thrusters\[0\]\.kappa_n = 0\.0"):
        load_scenario("paper", ['thrusters=[{name="a", kind="main", x_m=0, y_m=0, kappa_n=0}]'])


def test_legitimate_edge_values_still_load(paper):
    sc = load_scenario("paper", ["environment.waves.tp_s=0", "run.duration_s=0.015",
                                 "environment.waves.hs_m=0", "observer.nodes=1",
                                 "run.seed=4294967295"])
    assert sc.run.n_steps == 2 and sc.environment.waves.tp_used_s == pytest.approx(4.883)
    assert load_scenario("paper", ["run.dt_s=0.2"]).run.n_steps == 1500  # < 0.231 s: stable
    assert replace(paper.run, duration_s=MAX_STEPS * paper.run.dt_s).n_steps == MAX_STEPS
    assert RunParams(dt_s=1e-4, duration_s=1.0).n_steps == 10_000


def test_long_run_gets_one_estimate_line(paper, capsys):
    from dphil.cli.common import long_run_note

    long_run_note(paper.run, "simulate")
    assert capsys.readouterr().err == ""
    long_run_note(replace(paper.run, duration_s=1e5), "compare", runs=4)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dphil compare: 40,000,000 steps" in err and "GB" in err


def test_a_missing_required_key_is_named():
    from dphil.config import ConfigError
    from dphil.scenario import load_scenario

    with pytest.raises(ConfigError, match=r"events\[0\]: missing key 'speed_mps'"):
        load_scenario("paper", ['events=[{kind="squall",t0_s=10}]'])
