"""Every command-line flag and papermill parameter, wrong in three ways: a wrong type, a value out
of range, and an empty value. Each is exit 2 with one ``error: ...`` line that names the flag
or field, before any work starts (nothing is written, no training or sweep begins).

The cases come from the configuration's own field list (:func:`e2m2.config.flat_fields`) and
each command's own flags; a kind of wrong value that a field accepts is left out, with the
reason next to it.
"""

from __future__ import annotations

import pytest

import e2m2.eval.sweep
import e2m2.learn.loop
from e2m2.config import ConfigError, flat_fields, parse_seeds
from e2m2.launch import notebook_support, plan
from e2m2.launch.cli import main

FIELDS = flat_fields()
BOUNDED_ABOVE = {"seed", "start_steps", "batch_size"}
"""Integer fields with a maximum (seed < 2**31; start_steps < total_steps, batch_size <=
start_steps): 1e12 is out of range for them. The other integer fields have no maximum in the
config's validation (1e12 steps is allowed, if impractical), so only -1 is out of range."""
NAMES = {"env": "Ant-9x9", "method": "sac", "profile": "huge", "device": "tpu",
         "precision": "fp16", "capture": "jit", "observations": "local"}
"""An unknown name: the value out of range of a field that holds one of a list of names."""


def _kind(name: str) -> str:
    """The field's annotation as written (``int``, ``tuple[float, ...]``)."""
    annotation = FIELDS[name].type
    return annotation if isinstance(annotation, str) else getattr(annotation, "__name__",
                                                                  str(annotation))


def field_cases(name: str) -> list[tuple[str, str]]:
    """``(kind, value)`` of the wrong values of config field ``name``, as strings."""
    kind = _kind(name)
    if name == "results_dir":
        # any string is a path: a wrong type or range does not exist; only "" is wrong
        return [("empty", "")]
    if kind == "str":  # a name: "[1," is no name at all, an unknown name is out of range
        return [("type", "[1,"), ("range", NAMES[name]), ("empty", "")]
    if kind == "bool":  # true or false has no range
        return [("type", "maybe"), ("empty", "")]
    if name == "reference_point":
        return [("type", "[1,"), ("range", "[0, 0, 0]"), ("range", "[0, 1e999]"),
                ("empty", "")]
    if kind.startswith("tuple"):  # layer widths: >= 1, no maximum
        return [("type", "[1,"), ("range", "[0]"), ("range", "[64, -1]"), ("empty", "")]
    out_of_range = ["-1"] + (["1e12"] if kind == "float" or name in BOUNDED_ABOVE else [])
    return [("type", "abc"), *(("range", v) for v in out_of_range), ("empty", "")]


def _ids(cases):
    return [f"{name}-{kind}-{value!r}" for name, kind, value in cases]


TRAIN_CASES = [(name, kind, value) for name in FIELDS for kind, value in field_cases(name)]


@pytest.fixture
def no_work(monkeypatch, tmp_path):
    """Work in an empty folder; starting a training, a sweep or the plan's calibration fails."""
    def refuse(*args, **kwargs):
        raise AssertionError("work started although a value is wrong")

    monkeypatch.setattr(e2m2.learn.loop, "train", refuse)
    monkeypatch.setattr(e2m2.eval.sweep, "SweepEvaluator", refuse)
    monkeypatch.setattr(plan, "calibrate", refuse)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _one_line_error(capsys, argv: list[str]) -> str:
    """Run the command line in-process; assert exit 2 and one stderr line; return it."""
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own errors (an unknown choice, not an int)
        code = exit_.code
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == 2, (argv, code, captured.err)
    assert len(lines) == 1 and lines[0].startswith("error: "), (argv, captured.err)
    return lines[0]


def _names(line: str, name: str) -> bool:
    return name in line or "--" + name.replace("_", "-") in line


@pytest.mark.parametrize("name, kind, value", TRAIN_CASES, ids=_ids(TRAIN_CASES))
def test_train_flag(no_work, capsys, name, kind, value):
    line = _one_line_error(capsys, [
        "train", "--profile", "smoke", "--env", "Analytic-2", "--results-dir", str(no_work),
        "--" + name.replace("_", "-"), value])
    assert _names(line, name), line
    assert not any(no_work.iterdir())


# --- the other commands' own flags -----------------------------------------------------------
REFERENCE = ["evaluate", "--policy", "random", "--env", "Analytic-2"]
FLAG_CASES = [
    # evaluate (a reference policy)
    (REFERENCE, "env", "type", "[1,"), (REFERENCE, "env", "range", "Ant-9x9"),
    (REFERENCE, "env", "empty", ""),
    (REFERENCE, "policy", "type", "[1,"), (REFERENCE, "policy", "range", "best"),
    (REFERENCE, "policy", "empty", ""),
    (REFERENCE, "n-preferences", "type", "abc"), (REFERENCE, "n-preferences", "range", "1"),
    (REFERENCE, "n-preferences", "range", "-1"), (REFERENCE, "n-preferences", "empty", ""),
    (REFERENCE, "episodes-per-preference", "type", "abc"),
    (REFERENCE, "episodes-per-preference", "range", "0"),
    (REFERENCE, "episodes-per-preference", "empty", ""),
    (REFERENCE, "eval-seed", "type", "1.5"), (REFERENCE, "eval-seed", "range", "-1"),
    (REFERENCE, "eval-seed", "empty", ""),
    (REFERENCE, "reference-point", "type", "[1,"),
    (REFERENCE, "reference-point", "range", "[0, 0, 0]"),
    (REFERENCE, "reference-point", "empty", ""),
    # --results-dir: any string is a path (no wrong type or range); "" is not
    (REFERENCE, "results-dir", "empty", ""),
    # evaluate (a trained run): a folder that is no run; --run-dir takes any path otherwise
    (["evaluate"], "run-dir", "range", "no/such/run"), (["evaluate"], "run-dir", "empty", ""),
    # figures
    (["figures"], "results-dir", "range", "no/such/folder"),
    (["figures"], "results-dir", "empty", ""),
    # plan
    (["plan"], "profile", "type", "[1,"), (["plan"], "profile", "range", "huge"),
    (["plan"], "profile", "empty", ""),
    (["plan", "--profile", "smoke"], "env", "type", "[1,"),
    (["plan", "--profile", "smoke"], "env", "range", "Ant-9x9"),
    (["plan", "--profile", "smoke"], "env", "empty", ""),
    (["plan", "--profile", "smoke"], "methods", "type", "[1,"),
    (["plan", "--profile", "smoke"], "methods", "range", "e2m2 sac"),
    (["plan", "--profile", "smoke"], "methods", "empty", ""),
    # --seeds "" means the profile's seeds (make passes SEEDS= through): not a wrong value
    (["plan", "--profile", "smoke"], "seeds", "type", "0 abc"),
    (["plan", "--profile", "smoke"], "seeds", "range", "-1"),
    (["plan", "--profile", "smoke"], "seeds", "range", "4294967296"),
    (["plan", "--profile", "smoke"], "results-dir", "empty", ""),
    (["plan", "--profile", "smoke"], "sweep-preferences", "type", "abc"),
    (["plan", "--profile", "smoke"], "sweep-preferences", "range", "1"),
    (["plan", "--profile", "smoke"], "sweep-preferences", "empty", ""),
    (["plan", "--profile", "smoke"], "methods", "range", "e2m2 e2m2"),
    # the steps after training, as make reproduce passes them to the plan
    (["plan", "--profile", "smoke"], "render-steps", "type", "abc"),
    (["plan", "--profile", "smoke"], "render-steps", "range", "-1"),
    (["plan", "--profile", "smoke"], "render-steps", "empty", ""),
    (["plan", "--profile", "smoke"], "routing-preferences", "range", "1"),
    (["plan", "--profile", "smoke"], "routing-episodes", "range", "0"),
    (["plan", "--profile", "smoke"], "shift", "type", "0.9,0.1"),
    (["plan", "--profile", "smoke"], "shift", "empty", ""),
    (["plan", "--profile", "smoke"], "shift-seed", "range", "9"),  # smoke's seeds: 0
    (["plan", "--profile", "smoke"], "shift-seed", "empty", ""),
    (["plan", "--profile", "smoke"], "shift-seed", "type", "00"),  # make: seed00/, not seed0/
    # launch (RUNNER=ray/slurm) checks them too, before any fleet is sent
    (["launch", "--backend", "local", "--profile", "smoke", "--env", "Analytic-2"],
     "shift-seed", "range", "9"),
    (["launch", "--backend", "local", "--profile", "smoke", "--env", "Analytic-2"],
     "routing-preferences", "range", "1"),
    (["plan", "--profile", "smoke"], "jobs", "type", "abc"),
    (["plan", "--profile", "smoke"], "jobs", "range", "0"),
    (["plan", "--profile", "smoke"], "jobs", "empty", ""),
    # stop
    (["stop"], "results-dir", "range", "no/such/folder"), (["stop"], "results-dir", "empty", ""),
    (["stop"], "timeout", "type", "abc"), (["stop"], "timeout", "range", "0"),
    (["stop"], "timeout", "range", "-5"), (["stop"], "timeout", "range", "nan"),
    (["stop"], "timeout", "range", "inf"),
    (["stop"], "timeout", "empty", ""),
]


@pytest.mark.parametrize("base, flag, kind, value", FLAG_CASES,
                         ids=[f"{b[0]}-{f}-{k}-{v!r}" for b, f, k, v in FLAG_CASES])
def test_command_flag(no_work, capsys, base, flag, kind, value):
    results = [] if flag == "results-dir" else ["--results-dir", str(no_work)]
    line = _one_line_error(capsys, [*base, *results, f"--{flag}", value])
    # the plan's --seeds checks each seed: the line names "seed" (or "seeds")
    assert _names(line, {"seeds": "seed"}.get(flag, flag.replace("-", "_"))), line
    assert not any(no_work.iterdir())


def test_usage_errors_are_one_line_too(no_work, capsys):
    for argv, flag in [(["train", "--no-such-flag", "1"], "--no-such-flag"),
                       (["evaluate", "--n-preferences"], "--n-preferences"),
                       (["nope"], "nope"), (["plan", "--jobs", "x"], "--jobs")]:
        assert flag in _one_line_error(capsys, argv)


# --- papermill parameters --------------------------------------------------------------------
PARAMETER_CASES = [
    ("env", "type", 5), ("env", "range", "Ant-9x9"), ("env", "empty", ""),
    ("method", "type", 5), ("method", "range", "sac"), ("method", "empty", ""),
    ("seed", "type", "abc"), ("seed", "type", [1]), ("seed", "range", -1),
    ("seed", "range", 2**31), ("seed", "empty", ""),
    # seeds: "" is no fleet (its default); repeated seeds are out of its range
    ("seeds", "type", "0 x"), ("seeds", "type", 2.5), ("seeds", "range", "-1 2"),
    ("seeds", "range", "3 3"), ("seeds", "range", [0, 2**31]),
    ("profile", "type", 5), ("profile", "range", "huge"), ("profile", "empty", ""),
    # results_dir: any string is a path; a number is not one
    # ("" is the profile's own set folder, results/<profile>)
    ("results_dir", "type", 5), ("results_dir", "type", 0), ("results_dir", "type", False),
    ("total_steps", "type", "abc"), ("total_steps", "type", 2.5), ("total_steps", "range", -1),
    ("total_steps", "empty", ""),
    ("eval_every", "type", "abc"), ("eval_every", "range", 0), ("eval_every", "empty", ""),
    ("n_eval_preferences", "type", "abc"), ("n_eval_preferences", "range", 1),
    ("n_eval_preferences", "empty", ""),
    # overrides: "" is no override (its default); an unknown field is out of its range
    ("overrides", "type", 5), ("overrides", "range", "batch_sise=3"),
]
assert {name for name, _, _ in PARAMETER_CASES} == set(notebook_support.TRAIN_PARAMETERS)


def _one_line_config_error(call) -> str:
    with pytest.raises(ConfigError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message and message, message
    return message


@pytest.mark.parametrize("name, kind, value", PARAMETER_CASES,
                         ids=_ids(PARAMETER_CASES))
def test_train_notebook_parameter(no_work, name, kind, value):
    parameters = {"profile": "smoke", "env": "Analytic-2", "results_dir": str(no_work),
                  name: value}
    message = _one_line_config_error(lambda: notebook_support.train_configs(**parameters))
    assert name in message or (name == "overrides" and "overrides" in message), message


OVERRIDE_CASES = [(name, kind, value) for name in FIELDS for kind, value in field_cases(name)]


@pytest.mark.parametrize("name, kind, value", OVERRIDE_CASES, ids=_ids(OVERRIDE_CASES))
def test_train_notebook_override(no_work, name, kind, value):
    message = _one_line_config_error(lambda: notebook_support.train_config(
        profile="smoke", results_dir=str(no_work), overrides=f"{name}={value}"))
    assert name in message, message


SWEEP_CASES = [
    ("run_dir", "type", 5), ("run_dir", "range", "no/such/run"), ("run_dir", "empty", ""),
    ("n_preferences", "type", "abc"), ("n_preferences", "range", 1),
    ("n_preferences", "empty", ""),
    ("episodes_per_preference", "type", 1.5), ("episodes_per_preference", "range", 0),
    ("episodes_per_preference", "empty", ""),
    ("render_steps", "type", "abc"), ("render_steps", "range", -1), ("render_steps", "empty", ""),
    ("recompute", "type", "maybe"), ("recompute", "empty", ""),  # a yes/no has no range
]
FIGURES_CASES = [
    ("results_dir", "type", 5), ("results_dir", "type", 0), ("results_dir", "type", False),
    ("results_dir", "range", "no/such/folder"),
    ("results_dir", "empty", ""),
]
assert {n for n, _, _ in SWEEP_CASES} == set(notebook_support.SWEEP_PARAMETERS)
assert {n for n, _, _ in FIGURES_CASES} == set(notebook_support.FIGURES_PARAMETERS)


@pytest.mark.parametrize("name, kind, value", SWEEP_CASES, ids=_ids(SWEEP_CASES))
def test_sweep_notebook_parameter(no_work, name, kind, value):
    parameters = {"run_dir": str(no_work), "n_preferences": 4, "episodes_per_preference": 1,
                  name: value}
    message = _one_line_config_error(
        lambda: notebook_support.check_sweep_parameters(**parameters))
    assert name in message, message


@pytest.mark.parametrize("name, kind, value", FIGURES_CASES, ids=_ids(FIGURES_CASES))
def test_figures_notebook_parameter(no_work, name, kind, value):
    parameters = {"results_dir": str(no_work), name: value}
    message = _one_line_config_error(
        lambda: notebook_support.check_figures_parameters(**parameters))
    assert name in message, message


@pytest.mark.parametrize("command", ["figures", "routing", "preference-shift"])
def test_a_readers_old_profile_flag_says_that_the_set_is_one_folder(no_work, capsys, command):
    line = _one_line_error(capsys, [command, "--results-dir", "results", "--profile", "quick"])
    assert line == (f"error: --profile='quick' is not a flag of {command}: a set is one "
                    "folder, its profile recorded in its runs; give the set with --results-dir "
                    "(e.g. results/quick)")


# --- one seed parser -------------------------------------------------------------------------
SEED_CASES = [
    ("0 0 99999999999", "0 is repeated"), ("99999999999", "99999999999 is out of range"),
    ("2147483648", "2147483648 is out of range"), ("-1", "-1 is out of range"),
    ("0,abc", "'abc' is not an integer"), ("1 2.5", "'2.5' is not an integer"),
    ("3 3", "3 is repeated"),
    # make names a run's folder seed<k> from the word as written: seed01/ is not seed1/
    ("01", "'01' has a leading zero (a run's folder is seed<k>: write 1, not 01)"),
    # Python's int() takes these; make would name their folders seed+1/, seed1_0/
    ("+1", "'+1' is not an integer"), ("1_0", "'1_0' is not an integer"),
]


@pytest.mark.parametrize("value, reason", SEED_CASES, ids=[v for v, _ in SEED_CASES])
def test_every_seeds_flag_refuses_the_same_seeds_with_one_message(no_work, capsys, value,
                                                                  reason):
    expected = (f"error: --seeds={value!r} is not allowed: {reason}; one or more distinct "
                "integers in [0, 2**31)")
    with pytest.raises(ConfigError) as parsed:
        parse_seeds(value, "--seeds")
    assert f"error: {parsed.value}" == expected
    for command in (["train", "--env", "Analytic-2"], ["plan"], ["launch", "--backend", "local"]):
        line = _one_line_error(capsys, [*command, "--profile", "smoke", "--results-dir",
                                        str(no_work), "--seeds", value])
        assert line == expected, command
    assert parse_seeds("0, 1 2", "--seeds") == [0, 1, 2]
    assert parse_seeds([3, "1"], "seeds") == [3, 1]


# --- folders -----------------------------------------------------------------------------------
@pytest.mark.parametrize("command", [
    ["train", "--profile", "smoke", "--env", "Analytic-2"], ["plan", "--profile", "smoke"],
    ["launch", "--backend", "local", "--profile", "smoke", "--env", "Analytic-2"],
    ["evaluate", "--policy", "zero", "--env", "Analytic-2", "--n-preferences", "2"]],
    ids=lambda c: c[0])
@pytest.mark.parametrize("below", [False, True], ids=["the-file", "below-it"])
def test_a_results_dir_that_is_a_file_is_refused_before_any_work(no_work, capsys, command,
                                                                  below):
    (no_work / "afile").write_text("not a folder")
    given = no_work / "afile" / "set" if below else no_work / "afile"
    line = _one_line_error(capsys, [*command, "--results-dir", str(given)])
    assert "results_dir" in line or "--results-dir" in line, line
    reason = f"{no_work / 'afile'} is a file" if below else "it is a file"
    assert line.endswith(f"is not allowed: {reason}; a folder"), line
    assert [p.name for p in no_work.iterdir()] == ["afile"]


@pytest.mark.parametrize("inside", ["Ant-2x4", "Ant-2x4/e2m2", "Ant-2x4/e2m2/seed0"])
def test_a_folder_inside_a_set_names_the_set(no_work, capsys, inside):
    run = no_work / "myset" / "Ant-2x4" / "e2m2" / "seed0"
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")
    line = _one_line_error(capsys, ["figures", "--results-dir", f"myset/{inside}"])
    assert line == (f"error: results_dir='myset/{inside}' is not allowed: it is inside a set (a "
                    "set holds its runs at <env>/<method>/seed<k>/): pass the set's folder, "
                    "myset")
    assert sorted(p.name for p in (no_work / "myset").iterdir()) == ["Ant-2x4"]


@pytest.mark.parametrize("flag, value, backend", [
    ("--slurm-time-min", "5", "local"), ("--slurm-partition", "gpu", "ray"),
    ("--ray-address", "127.0.0.1:6379", "local"), ("--ray-num-cpus", "2", "slurm")])
def test_launch_refuses_another_backends_options(no_work, capsys, flag, value, backend):
    line = _one_line_error(capsys, ["launch", "--backend", backend, "--profile", "smoke",
                                    "--env", "Analytic-2", "--results-dir", str(no_work),
                                    flag, value])
    owner = "slurm" if flag.startswith("--slurm") else "ray"
    shown = value if flag in ("--slurm-time-min", "--ray-num-cpus") else repr(value)  # ints
    assert line == (f"error: {flag}={shown} is not allowed with --backend {backend}: it is an "
                    f"option of --backend {owner}")
