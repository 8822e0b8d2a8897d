"""Configuration: two frozen dataclasses, named profiles, validation and a JSON round trip.

- :class:`AlgorithmConfig` is what the learner needs (networks and update rule).
- :class:`RunConfig` is what the training loop needs (environment, budgets, evaluation, files)
  and holds an :class:`AlgorithmConfig`.

Field names are a contract shared by the command line (``--total-steps``), the notebooks'
papermill parameters (``total_steps``) and ``config.json``; they are unique across both classes
so that one flat namespace addresses every field (:func:`flat_fields`, :func:`build_config`).
Defaults are the paper's protocol and M = 4 experts; the other hyperparameters, which neither
the E2M2 paper nor MOMA-AC (Callaghan, Mason and Mannion, arXiv 2511.18181) lists, are those of
the first author's public prototype: TD3's standard values, a gradient-norm clip of 1.0 and a
router-entropy coefficient of 0.01 (docs/methods.md).

Every field is validated when the object is built (``__post_init__``), so a bad value is
rejected, with a message naming it and what is allowed, before any work starts.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from e2m2.methods import CANDIDATE, METHODS, MethodSpec, get_method

PRECISIONS = ("fp32", "bf16")
"""Matmul precisions of the update (:attr:`AlgorithmConfig.precision`)."""
CAPTURES = ("none", "compile")
"""How the update's losses run (:attr:`AlgorithmConfig.capture`)."""

PROFILES = ("smoke", "quick", "paper", "suite")


def default_results_dir(profile: str) -> str:
    """A profile's set folder when none is given: ``results/<profile>``."""
    return f"results/{profile}"


class ConfigError(ValueError):
    """A user-given value is not allowed; the message names the value and what is allowed."""


def _check(ok: bool, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name}={value!r} is not allowed: {allowed}")


def check_folder_path(name: str, path: str | os.PathLike) -> None:
    """A folder results can be written into: ``path`` itself, or its nearest existing parent,
    is a folder (not a file). Raises :class:`ConfigError` naming ``name``. Checked where runs
    are written (training, the plan, a launch, a reference sweep), never where a stored
    config is read: a run's ``results_dir`` is relative to where it was trained."""
    here = Path(path).expanduser().absolute()
    while not here.exists() and here != here.parent:
        here = here.parent
    if here.exists() and not here.is_dir():
        where = "it is a file" if here == Path(path).expanduser().absolute() else (
            f"{here} is a file")
        raise ConfigError(f"{name}={os.fspath(path)!r} is not allowed: {where}; a folder")


def _is_number(x: Any) -> bool:
    if not isinstance(x, int | float) or isinstance(x, bool):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an int too large for a float
        return False


def _positive_int(name: str, value: Any, minimum: int = 1) -> None:
    _check(isinstance(value, int) and not isinstance(value, bool) and value >= minimum,
           name, value, f"an integer >= {minimum}")


def _real(name: str, value: Any, lo: float, hi: float, lo_open=False, hi_open=False) -> None:
    ok = _is_number(value) and (value > lo if lo_open else value >= lo) and (
        value < hi if hi_open else value <= hi)
    lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
    _check(ok, name, value, f"a finite number in {lb}{lo}, {hi}{rb}")


def _hidden(name: str, value: Any, allow_empty: bool = False) -> None:
    ok = isinstance(value, tuple) and all(
        isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in value)
    ok = ok and (allow_empty or len(value) >= 1)
    _check(ok, name, value, "a tuple of positive layer widths" + ("" if allow_empty else
                                                                 " (at least one)"))


@dataclass(frozen=True)
class AlgorithmConfig:
    """Networks and update rule of MOMA-TD3 / MOMA-DDPG / E2M2 (paper §4, MOMA-AC reference)
    and of MOMA-AC's baselines (IND MO-TD3, outer-loop MA-TD3: how many sub-policies)."""

    method: str = CANDIDATE
    """Learner: one of ``METHODS``. ``e2m2`` = E2M2 on MOMA-TD3; ``moma-td3`` the baseline."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Actor trunk widths (ReLU). For ``moma-*`` with ``param_match`` they are widened."""
    critic_hidden_sizes: tuple[int, ...] = (256, 256)
    """Critic widths (ReLU); each critic is an MLP on [state, joint action, w]."""
    num_experts: int = 4
    """E2M2: experts per agent (M). Ignored by ``moma-*``."""
    expert_hidden_sizes: tuple[int, ...] = ()
    """E2M2: hidden layers inside each expert; () = one linear layer + tanh (the paper's)."""
    router_entropy_coef: float = 0.01
    """E2M2: lambda of eq. 3, the weight of the router's negative entropy in the actor loss."""
    router_log_eps: float = 1e-8
    """E2M2: the constant inside log(alpha) for numerical safety (paper §4.2)."""
    param_match: bool = True
    """``moma-*``: widen the actor trunk until its parameter count is closest to E2M2's."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Soft target update rate: target <- (1 - tau) target + tau online."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critic(s)."""
    batch_size: int = 256
    """Transitions per update."""
    policy_noise: float = 0.2
    """TD3 target-policy smoothing noise std (ignored by DDPG backbones)."""
    noise_clip: float = 0.5
    """TD3 clip of the target-policy noise (ignored by DDPG backbones)."""
    policy_delay: int = 2
    """Critic updates per actor/target update. DDPG backbones force 1."""
    grad_clip: float = 1.0
    """Max gradient norm of the actor and of the critics, per run; 0 disables clipping."""
    precision: str = "fp32"
    """Matmul precision of the update: ``fp32``, or ``bf16`` (bf16 matmuls, fp32 master
    weights, optimiser state, targets and losses; acting is always fp32)."""
    capture: str = "none"
    """``compile``: the critic and actor losses (forward and backward) through
    ``torch.compile``, falling back to eager with one warning where it cannot compile;
    ``none``: eager (the default; bit for bit reproducible)."""
    outer_loop_preferences: int = 5
    """Outer-loop methods (``ma-td3``): the number P of fixed preferences of a run's grid, one
    separately trained sub-policy each, linearly spaced like the evaluation sweep (from
    [0.01, 0.99] to [0.99, 0.01], ``e2m2.preferences.evaluation_sweep(P, d)``); an integer
    >= 2. A run then steps P env copies. Ignored by the other methods."""

    @property
    def spec(self) -> MethodSpec:
        """The method's registry entry (:mod:`e2m2.methods`): backbone, actor kind, style."""
        return get_method(self.method)

    @property
    def effective_policy_delay(self) -> int:
        """Policy delay actually used: DDPG updates the actor every step."""
        return self.policy_delay if self.spec.is_td3 else 1

    def __post_init__(self) -> None:
        _check(self.method in METHODS, "method", self.method, f"one of {', '.join(METHODS)}")
        _hidden("hidden_sizes", self.hidden_sizes)
        _hidden("critic_hidden_sizes", self.critic_hidden_sizes)
        _hidden("expert_hidden_sizes", self.expert_hidden_sizes, allow_empty=True)
        _positive_int("num_experts", self.num_experts)
        _real("router_entropy_coef", self.router_entropy_coef, 0.0, 1e3)
        _real("router_log_eps", self.router_log_eps, 0.0, 1e-2, lo_open=True)
        _check(isinstance(self.param_match, bool), "param_match", self.param_match,
               "true or false")
        _real("gamma", self.gamma, 0.0, 1.0, hi_open=True)
        _real("tau", self.tau, 0.0, 1.0, lo_open=True)
        _real("actor_lr", self.actor_lr, 0.0, 1.0, lo_open=True)
        _real("critic_lr", self.critic_lr, 0.0, 1.0, lo_open=True)
        _positive_int("batch_size", self.batch_size)
        _real("policy_noise", self.policy_noise, 0.0, 10.0)
        _real("noise_clip", self.noise_clip, 0.0, 10.0)
        _positive_int("policy_delay", self.policy_delay)
        _real("grad_clip", self.grad_clip, 0.0, 1e6)
        _check(self.precision in PRECISIONS, "precision", self.precision,
               f"one of {', '.join(PRECISIONS)}")
        _check(self.capture in CAPTURES, "capture", self.capture, f"one of {', '.join(CAPTURES)}")
        _positive_int("outer_loop_preferences", self.outer_loop_preferences, minimum=2)


@dataclass(frozen=True)
class RunConfig:
    """One training run: environment, budgets, evaluation protocol, output location."""

    env: str = "Ant-2x4"
    """Scenario name from ``e2m2.envs.SCENARIOS`` (``Ant-2x4`` is the paper's)."""
    observations: str = "paper"
    """Each agent's observation: ``paper`` (its own joints' positions and velocities plus the
    torso's, depth 0) or ``mamujoco`` (MaMuJoCo's defaults, depth 1: MOMA-AC's)."""
    seed: int = 0
    """Training seed: networks, replay sampling, exploration, preferences, env resets."""
    profile: str = "paper"
    """Profile whose defaults were applied (``smoke``, ``quick``, ``paper``, ``suite``)."""
    results_dir: str = default_results_dir("paper")
    """The set's folder (default ``results/<profile>``); the run lands in
    ``<results_dir>/<env>/<method>/seed<k>/``. (Runs written before sets had one layout
    record the folder above ``<profile>/`` here.)"""
    total_steps: int = 2_000_000
    """Environment steps of training (the x-axis of every curve)."""
    start_steps: int = 25_000
    """Uniform-random-action steps before learning starts (the replay warm-up)."""
    buffer_size: int = 1_000_000
    """Replay capacity (transitions)."""
    exploration_noise: float = 0.1
    """Std of the Gaussian noise added to each action while collecting data."""
    eval_every: int = 50_000
    """Environment steps between evaluations (one is also done at the end)."""
    n_eval_preferences: int = 100
    """Preferences in the evaluation sweep, linearly from [0.01, 0.99] to [0.99, 0.01]."""
    episodes_per_preference: int = 1
    """Evaluation episodes per preference, returns averaged (paper: 1; MOMA-AC: 5)."""
    eval_seed: int = 1_000_000
    """Base of the evaluation seeds (preference j, episode k: eval_seed + k * n + j); kept
    apart from training seeds so that every checkpoint is scored on the same starts."""
    checkpoint_every: int = 50_000
    """Environment steps between checkpoints (one is also written on Ctrl-C / SIGTERM)."""
    log_every: int = 1_000
    """Environment steps between rows of the training log (losses, router statistics)."""
    reference_point: tuple[float, ...] = (0.0, -3000.0)
    """Hypervolume reference point, one number per objective (paper: [0, -3000])."""
    torch_threads: int = 1
    """Torch intra-op threads; one per process is fastest here (run seeds side by side)."""
    device: str = "cpu"
    """Where the networks, the replay and the update live: ``cpu`` or ``cuda`` (or
    ``cuda:<index>``); env stepping is always on the CPU."""
    allow_slow_bf16: bool = False
    """Train with ``precision=bf16`` even where the device has no native bf16 matmuls (a CPU
    without AMX or AVX512-BF16), where bf16 runs many times slower than fp32; without it such
    a run stops before anything is written, naming the CPU and the measured cost. It changes
    no number, so a resume may set it either way."""
    tensorboard: bool = False
    """Also write TensorBoard event files under ``<run_dir>/tensorboard/`` as the run goes
    (hypervolume, EUM, losses, router statistics; local files, no network); the CSV files stay
    the record. Needs the tensorboard package: ``pip install "e2m2[tensorboard]"``."""
    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    """The learner's configuration."""

    @property
    def method(self) -> str:
        """Shortcut for ``algorithm.method``."""
        return self.algorithm.method

    def __post_init__(self) -> None:
        # imported here: envs is downstream-free but heavy (mujoco); config must stay light
        from e2m2.envs.registry import SCENARIOS

        _check(isinstance(self.env, str) and self.env in SCENARIOS, "env", self.env,
               f"one of {', '.join(SCENARIOS)}")
        from e2m2.envs.registry import OBSERVATIONS

        _check(self.observations in OBSERVATIONS, "observations", self.observations,
               f"one of {', '.join(OBSERVATIONS)}")
        trainable = [name for name, sc in SCENARIOS.items() if sc.has_batched_stepper]
        _check(SCENARIOS[self.env].has_batched_stepper, "env", self.env,
               f"a scenario whose batched stepper is written: {', '.join(trainable)} (the "
               "others are ParallelEnvs only so far)")
        _check(isinstance(self.seed, int) and not isinstance(self.seed, bool) and
               0 <= self.seed < 2**31, "seed", self.seed, "an integer in [0, 2**31)")
        _check(self.profile in PROFILES, "profile", self.profile,
               f"one of {', '.join(PROFILES)}")
        _check(isinstance(self.results_dir, str) and self.results_dir != "", "results_dir",
               self.results_dir, "a non-empty path")
        _positive_int("total_steps", self.total_steps)
        _positive_int("start_steps", self.start_steps, minimum=0)
        _positive_int("buffer_size", self.buffer_size)
        _real("exploration_noise", self.exploration_noise, 0.0, 10.0)
        _positive_int("eval_every", self.eval_every)
        _positive_int("n_eval_preferences", self.n_eval_preferences, minimum=2)
        _positive_int("episodes_per_preference", self.episodes_per_preference)
        _positive_int("eval_seed", self.eval_seed, minimum=0)
        _positive_int("checkpoint_every", self.checkpoint_every)
        _positive_int("log_every", self.log_every)
        _positive_int("torch_threads", self.torch_threads)
        _check(isinstance(self.device, str) and (self.device in ("cpu", "cuda") or (
            self.device.startswith("cuda:") and self.device[5:].isdigit())), "device",
            self.device, "cpu, cuda or cuda:<index>")
        _check(isinstance(self.tensorboard, bool), "tensorboard", self.tensorboard,
               "true or false")
        _check(isinstance(self.allow_slow_bf16, bool), "allow_slow_bf16", self.allow_slow_bf16,
               "true or false")
        _check(isinstance(self.reference_point, tuple) and all(
            _is_number(x) for x in self.reference_point), "reference_point",
            self.reference_point, "a list of finite numbers, one per objective")
        n_obj = SCENARIOS[self.env].n_objectives
        _check(len(self.reference_point) == n_obj, "reference_point", list(self.reference_point),
               f"{n_obj} numbers for {self.env}'s objectives {SCENARIOS[self.env].objective_names}")
        _check(isinstance(self.algorithm, AlgorithmConfig), "algorithm", self.algorithm,
               "an AlgorithmConfig")
        batch = self.algorithm.batch_size
        _check(batch <= max(self.start_steps, 1) or self.start_steps == 0, "batch_size", batch,
               f"at most start_steps={self.start_steps} (the warm-up must fill one batch)")
        _check(batch <= self.buffer_size, "batch_size", batch,
               f"at most buffer_size={self.buffer_size}")
        _check(self.start_steps < self.total_steps, "start_steps", self.start_steps,
               f"less than total_steps={self.total_steps}")

    # --- paths ---------------------------------------------------------------------------
    def run_dir(self) -> str:
        """``<results_dir>/<env>/<method>/seed<k>``."""
        return os.path.join(self.results_dir, self.env, self.method, f"seed{self.seed}")

    # --- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Nested plain-JSON dict (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        data = dict(data)
        algo = dict(data.pop("algorithm", {}))
        return cls(**_coerce(cls, data), algorithm=AlgorithmConfig(**_coerce(AlgorithmConfig,
                                                                              algo)))

    def flat_json(self) -> dict[str, Any]:
        """:meth:`flat` as plain JSON values (tuples become lists)."""
        return json.loads(json.dumps(self.flat()))

    def flat(self) -> dict[str, Any]:
        """Every field in one namespace (the CLI / notebook / config.json contract)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "algorithm"}
        out.update({f.name: getattr(self.algorithm, f.name) for f in fields(AlgorithmConfig)})
        return out


def parse_seeds(values: Any, name: str = "seeds") -> list[int]:
    """The seeds of a fleet from a list (``[0, 1]``, ``["0", "1"]``, ``["0 1", "2"]``) or one
    string (``"0 1 2"``, ``"0,1,2"``): distinct integers in [0, 2**31), at least one. The one
    parser of seeds (the command line's ``--seeds`` of ``train``, ``plan`` and ``launch``, and
    the notebooks' ``seeds``): a string, alone or in a list, is split at spaces and commas.

    Raises:
        ConfigError: naming ``name``, the value and what is allowed.
    """
    allowed = "one or more distinct integers in [0, 2**31)"
    if isinstance(values, int) and not isinstance(values, bool):
        values = [values]  # papermill's `-p seeds 3`
    items = [values] if isinstance(values, str) else values
    if isinstance(items, list | tuple):
        items = [word for item in items
                 for word in (item.replace(",", " ").split() if isinstance(item, str) else [item])]
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{name}={values!r} is not allowed: {allowed}")
    shown = values if isinstance(values, str) else " ".join(str(v) for v in values)
    seeds: list[int] = []
    for item in items:
        number = item
        if isinstance(item, str):
            word = item.strip()
            if re.fullmatch(r"0\d+", word, re.ASCII):
                raise ConfigError(f"{name}={shown!r} is not allowed: {item!r} has a leading "
                                  f"zero (a run's folder is seed<k>: write {int(word)}, not "
                                  f"{word}); {allowed}")
            # digits as make and the run folders spell them: int() would also take "+1",
            # "1_0" or other scripts' digits, which name another folder than seed<k>
            number = int(word) if re.fullmatch(r"0|-?[1-9]\d*", word, re.ASCII) else None
        if not isinstance(number, int) or isinstance(number, bool):
            raise ConfigError(f"{name}={shown!r} is not allowed: {item!r} is not an integer; "
                              f"{allowed}")
        if not 0 <= number < 2**31:
            raise ConfigError(f"{name}={shown!r} is not allowed: {number} is out of range; "
                              f"{allowed}")
        if number in seeds:
            raise ConfigError(f"{name}={shown!r} is not allowed: {number} is repeated; "
                              f"{allowed}")
        seeds.append(number)
    return seeds


# --- profiles ------------------------------------------------------------------------------
PROFILE_DEFAULTS: dict[str, dict[str, Any]] = {
    # CI: the whole pipeline in minutes. Tiny networks keep the updates cheap.
    "smoke": dict(total_steps=3_000, start_steps=1_000, eval_every=1_500,
                  n_eval_preferences=5, checkpoint_every=1_500, log_every=500,
                  buffer_size=10_000, batch_size=64, hidden_sizes=(64, 64),
                  critic_hidden_sizes=(64, 64)),
    # A real, small reproduction: 2 methods x 2 seeds in about an hour on 2 cores (one run
    # per core, ~100 training steps/s each; see README).
    "quick": dict(total_steps=100_000, start_steps=10_000, eval_every=10_000,
                  n_eval_preferences=20, checkpoint_every=10_000, buffer_size=100_000),
    # The paper's protocol.
    "paper": dict(),
    # MOMA-AC's protocol on the MaMuJoCo suite (Callaghan, Mason and Mannion, 2025): MaMuJoCo's
    # default observations, 500k steps, every 50k an evaluation of 100 preferences x 5
    # deterministic episodes (returns averaged), hypervolume reference point (-1000, -1000).
    # Checkpoints every 10k steps: a run of hours loses at most minutes when killed.
    "suite": dict(observations="mamujoco", total_steps=500_000, episodes_per_preference=5,
                  reference_point=(-1000.0, -1000.0), checkpoint_every=10_000),
}
"""Overrides of the dataclass defaults per profile."""

PROFILE_SEEDS = {"smoke": (0,), "quick": (0, 1), "paper": (0, 1, 2, 3, 4), "suite": (0, 1, 2)}
"""Seeds that ``make reproduce`` runs per profile (``SEEDS=...`` overrides)."""

PROFILE_SWEEP_PREFERENCES = {"smoke": 10, "quick": 100, "paper": 100, "suite": 100}
"""Preferences of each final policy's sweep (``sweep.csv``) per profile; the paper's 100 for
every real profile. The Makefile reads this and :data:`PROFILE_SEEDS` before ``.venv``
exists, so this module imports nothing outside the standard library at import time."""


def flat_fields() -> dict[str, dataclasses.Field]:
    """Every overridable field by name (RunConfig's then AlgorithmConfig's)."""
    out = {f.name: f for f in fields(RunConfig) if f.name != "algorithm"}
    out.update({f.name: f for f in fields(AlgorithmConfig)})
    return out


def field_doc(name: str) -> str:
    """The docstring of a field (read from the source), for ``--help``."""
    return _field_docs().get(name, "")


@functools.cache
def _field_docs() -> dict[str, str]:
    """Every field's docstring, read from the source once (``--help`` of each command)."""
    import inspect
    import re

    docs: dict[str, str] = {}
    for cls in (RunConfig, AlgorithmConfig):
        src = inspect.getsource(cls)
        for name in (f.name for f in fields(cls)):
            m = re.search(rf"^\s+{name}: [^\n]*\n\s+\"\"\"(.*?)\"\"\"", src, re.S | re.M)
            if m:
                docs.setdefault(name, " ".join(m.group(1).split()))
    return docs


def build_config(profile: str = "paper", **overrides: Any) -> RunConfig:
    """Profile defaults, then ``overrides`` (flat names; ``None`` means "not given").

    Values are coerced from the strings that papermill or a CLI may pass (``"1e-3"``,
    ``"[0, -3000]"``, ``"true"``) and then validated; a wrong one raises :class:`ConfigError`.
    """
    _check(profile in PROFILES, "profile", profile, f"one of {', '.join(PROFILES)}")
    known = flat_fields()
    unknown = sorted(k for k in overrides if k not in known)
    if unknown:
        raise ConfigError(f"unknown config field(s) {unknown}; known: {', '.join(known)}")
    values = {**PROFILE_DEFAULTS[profile], "profile": profile,
              "results_dir": default_results_dir(profile)}
    values.update({k: v for k, v in overrides.items() if v is not None})
    # a scenario whose returns need another reference point than the profile's brings its own
    # (the forward-backward HalfCheetah); an explicit reference_point still wins
    from e2m2.envs.registry import SCENARIOS

    scenario = SCENARIOS.get(values.get("env", RunConfig.env))
    if scenario is not None and scenario.reference_point is not None and overrides.get(
            "reference_point") is None:
        values["reference_point"] = scenario.reference_point
    values = {k: _coerce_value(known[k], k, v) for k, v in values.items()}
    run_names = {f.name for f in fields(RunConfig)}
    algo = AlgorithmConfig(**{k: v for k, v in values.items() if k not in run_names})
    return RunConfig(**{k: v for k, v in values.items() if k in run_names}, algorithm=algo)


def _coerce(cls, data: dict[str, Any]) -> dict[str, Any]:
    names = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"unknown config field(s) {unknown} for {cls.__name__}")
    return {k: _coerce_value(names[k], k, v) for k, v in data.items()}


def _allowed(kind: str) -> str:
    """What a value of a field of type ``kind`` (its annotation) looks like, for messages."""
    if kind.startswith("tuple"):
        return ("a list of integers such as [64, 64] ([] for none)" if "int" in kind else
                "a list of numbers such as [0, -3000]")
    return {"bool": "true or false", "int": "an integer", "float": "a number"}.get(kind,
                                                                                   "a value")


def _coerce_value(f: dataclasses.Field, name: str, value: Any) -> Any:
    """Turn strings and lists (from JSON, YAML, papermill, argparse) into the field's type.

    An empty string is never a value of a non-string field (``[]`` is the empty list)."""
    kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    if isinstance(value, str):
        text = value.strip()
        if kind != "str":
            _check(text != "", name, value, _allowed(kind))
        if kind == "bool":
            low = text.lower()
            _check(low in ("true", "false", "1", "0", "yes", "no"), name, value, "true or false")
            return low in ("true", "1", "yes")
        if kind.startswith("tuple"):
            try:
                value = json.loads(text if text.startswith("[") else f"[{text}]")
            except json.JSONDecodeError:
                raise ConfigError(f"{name}={value!r} is not allowed: {_allowed(kind)}") from None
        elif kind in ("int", "float"):
            try:
                num = float(text)
            except ValueError:
                raise ConfigError(f"{name}={value!r} is not allowed: {_allowed(kind)}") from None
            if kind == "int":
                _check(num.is_integer(), name, value, "an integer")
                return int(num)
            return num
        else:
            return text
    if kind.startswith("tuple") and isinstance(value, list | tuple):
        is_int = "int" in kind
        out = []
        for v in value:
            ok = _is_number(v) if not isinstance(v, str) else False
            _check(ok, name, value, "a list of finite numbers")
            if is_int:
                _check(float(v).is_integer(), name, value, "a list of integers")
                v = int(v)
            else:
                v = float(v)
            out.append(v)
        return tuple(out)
    if kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind == "int" and isinstance(value, float) and value.is_integer():
        return int(value)
    return value
