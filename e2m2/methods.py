"""The learners as data: one :class:`MethodSpec` per method (backbone, actor, label, plot style).

A new method or baseline is one entry in :data:`METHOD_SPECS` plus, when its actor or update
rule is new, that actor in :mod:`e2m2.learn.networks` (dispatched on :attr:`MethodSpec.actor`)
or that rule in :mod:`e2m2.learn.learner` (dispatched on :attr:`MethodSpec.backbone`). Nothing
else in the package names a method: the command line, the configuration, the plan, the figures
and the benchmarks all read this table. Pure data: imports nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass

OKABE_ITO = {
    "orange": "#E69F00", "sky_blue": "#56B4E9", "bluish_green": "#009E73",
    "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7", "black": "#000000",
}
"""The Okabe-Ito palette (Okabe and Ito, 2008): distinguishable under common colour-vision
deficiencies and in greyscale by lightness."""

BACKBONES = ("td3", "ddpg")
"""Update rules: ``td3`` (twin critics, target-policy smoothing, delayed actor; Fujimoto et
al., 2018) and ``ddpg`` (one critic, actor every step; Lillicrap et al., 2016)."""

ACTORS = ("multi_head", "experts", "independent")
"""Actor kinds: ``multi_head`` (MOMA-AC: a shared trunk with one head per agent),
``experts`` (E2M2: each agent's head replaced by M experts blended by a preference router) and
``independent`` (IND: every agent its own actor and its own critics on its own observation and
action; nothing shared, no centralised critic)."""

EUM_KINDS = ("conditioned", "coverage_set")
"""How a method's expected utility (EUM) is computed from a sweep's rows
(:func:`e2m2.runs.score_sweep`): ``conditioned`` (one policy conditioned on the preference:
row ``i``'s return scored under its own ``w_i``, :func:`e2m2.metrics.expected_utility`) and
``coverage_set`` (a finite set of fixed-preference policies, one per row: each of the linear
sweep's preferences scored by the set's best policy for it,
:func:`e2m2.metrics.coverage_set_utility`)."""


@dataclass(frozen=True)
class MethodSpec:
    """What a method is, and how it looks in every figure."""

    name: str
    """The method's name on the command line, in folders and in results files."""
    backbone: str
    """Update rule, one of :data:`BACKBONES`."""
    actor: str
    """Actor kind, one of :data:`ACTORS`."""
    label: str
    """Name shown in legends and tables (the paper's)."""
    colour: str
    """Line and marker colour (Okabe-Ito)."""
    marker: str
    """Marker of its points (a second cue besides colour)."""
    linestyle: str
    """Line style (DDPG variants dashed)."""
    outer_loop: bool = False
    """An *outer-loop* method (MOMA-AC's outer-loop MA-TD3): one run trains
    ``outer_loop_preferences`` separate scalarised learners, sub-policy ``p`` only ever on the
    fixed preference ``w_p`` of a linear grid, each with its own env copy, replay, noise and
    seeds; the union of their policies is the run's front
    (:class:`e2m2.learn.baselines.OuterLoopLearner`)."""
    eum: str = "conditioned"
    """How its EUM is computed from a sweep, one of :data:`EUM_KINDS`."""

    @property
    def is_td3(self) -> bool:
        """True for the TD3 backbone."""
        return self.backbone == "td3"

    @property
    def has_experts(self) -> bool:
        """True when the actor is E2M2's mixture of experts (it has a router to log)."""
        return self.actor == "experts"

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES or self.actor not in ACTORS:
            raise ValueError(f"method {self.name!r}: backbone {self.backbone!r} must be one of "
                             f"{BACKBONES} and actor {self.actor!r} one of {ACTORS}")
        if self.eum not in EUM_KINDS:
            raise ValueError(f"method {self.name!r}: eum {self.eum!r} must be one of "
                             f"{EUM_KINDS}")


METHOD_SPECS: dict[str, MethodSpec] = {spec.name: spec for spec in (
    MethodSpec("e2m2", "td3", "experts", "E2M2", OKABE_ITO["vermillion"], "o", "-"),
    MethodSpec("moma-td3", "td3", "multi_head", "MOMA-AC (TD3, parameter-matched)",
               OKABE_ITO["blue"], "s", "-"),
    MethodSpec("e2m2-ddpg", "ddpg", "experts", "E2M2 (DDPG)", OKABE_ITO["orange"], "^", "--"),
    MethodSpec("moma-ddpg", "ddpg", "multi_head", "MOMA-AC (DDPG, parameter-matched)",
               OKABE_ITO["sky_blue"], "v", "--"),
    MethodSpec("ind-mo-td3", "td3", "independent", "IND MO-TD3", OKABE_ITO["bluish_green"],
               "D", "-."),
    MethodSpec("ma-td3", "td3", "multi_head", "Outer-loop MA-TD3", OKABE_ITO["reddish_purple"],
               "P", ":", outer_loop=True, eum="coverage_set"),
)}
"""Every method, in legend order."""

METHODS = tuple(METHOD_SPECS)
"""Method names, in legend order."""

CANDIDATE = "e2m2"
"""The method whose improvement is reported (E2M2 on the TD3 backbone)."""

BASELINE = "moma-td3"
"""The method the headline improvement is measured against (parameter-matched MOMA-AC)."""

DEFAULT_METHODS = (CANDIDATE, BASELINE)
"""What ``make reproduce`` and the plan compare unless told otherwise."""


def get_method(name: str) -> MethodSpec:
    """The spec of ``name``; a ValueError lists the known methods."""
    try:
        return METHOD_SPECS[name]
    except (KeyError, TypeError):
        raise ValueError(f"method={name!r} is not allowed: one of {', '.join(METHODS)}") from None


def method_style(name: str) -> MethodSpec:
    """The spec of ``name`` for drawing; an unknown method gets its own name in grey (never an
    error: a figure of results from a newer method must still draw)."""
    return METHOD_SPECS.get(name) or MethodSpec(str(name), "td3", "multi_head", str(name),
                                                "#777777", "D", ":")


def eum_of(name: str) -> str:
    """How the EUM of ``name``'s sweeps is computed (:attr:`MethodSpec.eum`); a name outside
    the table (the reference ``random-policy`` / ``zero-policy``, or results of a newer
    method) is one policy evaluated at each preference: ``conditioned``."""
    spec = METHOD_SPECS.get(name)
    return spec.eum if spec is not None else "conditioned"


def multi_head_method(backbone: str) -> str:
    """The plain multi-head method of ``backbone`` (``moma-td3``, ``moma-ddpg``): the learner
    that an independent or outer-loop method of that backbone trains inside."""
    for spec in METHOD_SPECS.values():
        if spec.backbone == backbone and spec.actor == "multi_head" and not spec.outer_loop:
            return spec.name
    raise ValueError(f"backbone={backbone!r} has no multi-head method: one of {BACKBONES}")


def method_order(names) -> list[str]:
    """Known methods in :data:`METHOD_SPECS` order, then the others alphabetically."""
    present = set(names)
    known = [m for m in METHOD_SPECS if m in present]
    return known + sorted(present - set(known))
