"""Checkpoints: the loop's own state and one save / restore of everything a resume needs.

A checkpoint holds the learner (networks, targets, optimisers, its generator), the replay
buffer, the collector (env physics, observations, preferences, episode bookkeeping, every
collection generator), the :class:`LoopState` (step, logs, episodes, wall time), torch's global
RNG and the run's config. It is written atomically (:func:`e2m2.io.atomic_torch_save`) and
loaded with ``torch.load(weights_only=True)`` (no pickled code runs), so numpy values are
stored as tensors. Restoring all of it makes a resumed run equal an uninterrupted one bit for
bit on CPU.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from e2m2.config import ConfigError, RunConfig
from e2m2.io import atomic_torch_save
from e2m2.learn.learner import LogKey

CHECKPOINT_FORMAT = 2
"""Version of the checkpoint layout; a checkpoint of another version is refused clearly."""

VOLATILE_FIELDS = ("results_dir", "checkpoint_every", "log_every")
"""Config fields a resume may change; every other field must equal the checkpoint's
(``total_steps`` included: it sizes the replay)."""


class Stateful(Protocol):
    """Anything with ``state_dict()`` / ``load_state_dict(state)``."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclass
class LoopState:
    """The training loop's own state: its position, its logs and its clock."""

    step: int = 0
    """Env steps done (per env copy of the run)."""
    train_log: list[dict[str, Any]] = field(default_factory=list)
    """Long-form rows of ``train_log.csv`` written so far (step, name, agent, expert, value)."""
    interval_logs: dict[LogKey, list[float]] = field(default_factory=dict)
    """Update logs since the last ``train_log`` row (averaged into the next one)."""
    episodes: list[dict[str, Any]] = field(default_factory=list)
    """Rows of ``episodes.csv``: every finished training episode."""
    elapsed_before_s: float = 0.0
    """Wall time of earlier sessions of this run (before the last resume)."""
    session_start: float = field(default_factory=time.time)
    """``time.time()`` when this session started (not saved)."""

    @property
    def wall_time_s(self) -> float:
        """Wall time of the run so far, all sessions together."""
        return self.elapsed_before_s + time.time() - self.session_start

    def log_update(self, logs: Mapping[LogKey, float]) -> None:
        """Keep one update's logs for the next training-log row."""
        for key, value in logs.items():
            self.interval_logs.setdefault(key, []).append(value)

    def flush_logs(self) -> None:
        """Average the kept update logs into long-form training-log rows at this step."""
        for key, values in self.interval_logs.items():
            self.train_log.append({"step": self.step, "name": key.name, "agent": key.agent,
                                   "expert": key.expert, "value": float(np.mean(values))})
        self.interval_logs = {}

    def state_dict(self) -> dict[str, Any]:
        """Plain values only (a ``weights_only`` checkpoint)."""
        return {"step": self.step, "train_log": self.train_log,
                "interval_logs": [[*key, values] for key, values in self.interval_logs.items()],
                "episodes": self.episodes, "wall_time_s": self.wall_time_s}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the clock continues from the saved wall time."""
        self.step = int(state["step"])
        self.train_log = list(state["train_log"])
        self.interval_logs = {LogKey(name, agent, expert): list(values)
                              for name, agent, expert, values in state["interval_logs"]}
        self.episodes = list(state["episodes"])
        self.elapsed_before_s = float(state["wall_time_s"])
        self.session_start = time.time()


NUMPY_TAG = "__numpy__"
"""Key that marks a numpy array stored as a tensor (so that it comes back as numpy)."""


def _to_tensors(tree: Any) -> Any:
    """numpy arrays -> tagged tensors (``torch.load(weights_only=True)`` loads no numpy
    objects); tensors and plain values pass through."""
    if isinstance(tree, np.ndarray):
        return {NUMPY_TAG: torch.from_numpy(np.ascontiguousarray(tree))}
    if isinstance(tree, dict):
        return {k: _to_tensors(v) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [_to_tensors(v) for v in tree]
    if isinstance(tree, np.generic):
        return tree.item()
    return tree


def _to_numpy(tree: Any) -> Any:
    """Inverse of :func:`_to_tensors`: tagged tensors back to numpy, the rest unchanged."""
    if isinstance(tree, dict):
        if set(tree) == {NUMPY_TAG}:
            return tree[NUMPY_TAG].numpy()
        return {k: _to_numpy(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_to_numpy(v) for v in tree]
    return tree


def _comparable(flat: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in flat.items() if k not in VOLATILE_FIELDS}


def save_checkpoint(path: str | Path, cfg: RunConfig, parts: Mapping[str, Stateful]) -> None:
    """Write every part's ``state_dict()`` (by name), torch's RNG and the config to ``path``.

    ``parts`` holds the stateful pieces of the run (learner, replay, collector, loop); numpy
    arrays in their states are stored as tagged tensors and come back as numpy.
    """
    payload = {name: _to_tensors(part.state_dict()) for name, part in parts.items()}
    payload.update(format=CHECKPOINT_FORMAT, config_json=json.dumps(cfg.flat_json()),
                   torch_rng=torch.get_rng_state())
    atomic_torch_save(payload, path)


def load_checkpoint(path: str | Path, cfg: RunConfig, parts: Mapping[str, Stateful]) -> None:
    """Restore :func:`save_checkpoint` into ``parts``.

    Raises:
        ConfigError: the checkpoint was made with other settings (naming them) or by another
            version of the checkpoint layout.
    """
    saved = torch.load(path, weights_only=True)
    if saved.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path} is a checkpoint of another layout (format "
                          f"{saved.get('format', 1)}, this version reads {CHECKPOINT_FORMAT}); "
                          "remove the run folder to start the run over")
    before, now = _comparable(json.loads(saved["config_json"])), _comparable(cfg.flat_json())
    changed = sorted(k for k in before.keys() | now.keys() if before.get(k) != now.get(k))
    if changed:
        raise ConfigError(f"{Path(path).parent.parent} holds a checkpoint made with other "
                          f"settings ({', '.join(changed)}); use another results_dir or "
                          "delete it")
    for name, part in parts.items():
        part.load_state_dict(_to_numpy(saved[name]))
    torch.set_rng_state(saved["torch_rng"])
