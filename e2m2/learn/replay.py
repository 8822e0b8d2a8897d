"""Preallocated ring replay buffer of multi-objective multi-agent transitions.

One row is ``(o, s, a, r, o', s', terminated, w)`` (MOMA-AC's data
collection): per-agent observations, the global state for the centralised critic, the joint
action, the reward VECTOR, the next observations / state, the termination flag and the
episode's preference ``w``. ``terminated`` is 1 only for a true termination; a time-limit
truncation is stored as 0 so that the TD target keeps bootstrapping through it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from e2m2.envs.dims import Dims


class Batch(NamedTuple):
    """A sampled minibatch (float32 tensors, leading dimension B)."""

    obs: Tensor
    """``[B, A, O]`` per-agent observations."""
    state: Tensor
    """``[B, S]`` global state."""
    actions: Tensor
    """``[B, A, act]`` joint action taken (with exploration noise)."""
    rewards: Tensor
    """``[B, d]`` reward vector."""
    next_obs: Tensor
    """``[B, A, O]``."""
    next_state: Tensor
    """``[B, S]``."""
    terminated: Tensor
    """``[B]`` 1.0 for a true termination, 0.0 otherwise (truncation included)."""
    preferences: Tensor
    """``[B, d]`` the preference w the transition was collected under."""


_FIELDS = Batch._fields


class ReplayBuffer:
    """Fixed-capacity FIFO ring of transitions, sampled uniformly with its own generator.

    Storage is allocated once (``torch.zeros``, so untouched pages cost no memory), and
    :meth:`sample` draws indices from a ``torch.Generator`` seeded with ``seed``, so sampling
    is reproducible and independent of the global torch RNG.
    """

    def __init__(self, capacity: int, dims: Dims, seed: int):
        if not isinstance(capacity, int) or isinstance(capacity, bool) or capacity < 1:
            raise ValueError(f"capacity={capacity!r} is not allowed: an integer >= 1")
        self.capacity = capacity
        self.dims = dims
        a, o, s = dims.n_agents, dims.obs_dim, dims.state_dim
        self._shapes: dict[str, tuple[int, ...]] = {
            "obs": (a, o), "state": (s,), "actions": (a, dims.action_dim),
            "rewards": (dims.n_objectives,), "next_obs": (a, o), "next_state": (s,),
            "terminated": (), "preferences": (dims.n_objectives,)}
        self._storage = {name: torch.zeros((capacity, *shape), dtype=torch.float32)
                         for name, shape in self._shapes.items()}
        self._ptr = 0  # next row to write
        self._size = 0  # rows filled
        self._generator = torch.Generator().manual_seed(int(seed))

    def __len__(self) -> int:
        return self._size

    def add(self, obs: np.ndarray, state: np.ndarray, actions: np.ndarray,
            rewards: np.ndarray, next_obs: np.ndarray, next_state: np.ndarray,
            terminated: np.ndarray, preferences: np.ndarray) -> None:
        """Append N transitions (every argument has leading dimension N >= 1).

        The oldest rows are overwritten once the buffer is full; if N exceeds the capacity
        only the last ``capacity`` transitions are kept.
        """
        values = dict(obs=obs, state=state, actions=actions, rewards=rewards, next_obs=next_obs,
                      next_state=next_state, terminated=terminated, preferences=preferences)
        arrays: dict[str, Tensor] = {}
        n = None
        for name, value in values.items():
            arr = np.asarray(value, dtype=np.float32)
            if n is None:
                n = arr.shape[0] if arr.ndim > 0 else 0
            expected = (n, *self._shapes[name])
            if arr.shape != expected or n < 1:
                raise ValueError(f"ReplayBuffer.add: {name} has shape {arr.shape}, expected "
                                 f"{expected} (leading batch dimension N >= 1)")
            arrays[name] = torch.from_numpy(arr)
        assert n is not None
        if n > self.capacity:  # only the newest `capacity` rows can survive anyway
            arrays = {k: v[n - self.capacity:] for k, v in arrays.items()}
            n = self.capacity
        # at most two contiguous slices: [ptr, end) and the wrapped-around [0, rest)
        first = min(n, self.capacity - self._ptr)
        for name, value in arrays.items():
            store = self._storage[name]
            store[self._ptr:self._ptr + first] = value[:first]
            if first < n:
                store[:n - first] = value[first:]
        self._ptr = (self._ptr + n) % self.capacity
        self._size = min(self._size + n, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        if self._size == 0:
            raise ValueError("ReplayBuffer.sample: the buffer is empty")
        idx = torch.randint(0, self._size, (batch_size,), generator=self._generator)
        return Batch(*(self._storage[name].index_select(0, idx) for name in _FIELDS))

    # --- checkpointing ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Filled rows, ring position and generator state (``torch.load(weights_only=True)``-safe).

        The stored rows are ``.clone()``d: ``torch.save`` of a slice would write the whole
        preallocated storage behind it.
        """
        return {
            "capacity": self.capacity,
            "dims": [self.dims.n_agents, self.dims.obs_dim, self.dims.state_dim,
                     self.dims.action_dim, self.dims.n_objectives],
            "ptr": self._ptr,
            "size": self._size,
            "generator": self._generator.get_state(),
            "data": {name: store[:self._size].clone() for name, store in self._storage.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the capacity and dims must be this buffer's."""
        dims = [self.dims.n_agents, self.dims.obs_dim, self.dims.state_dim,
                self.dims.action_dim, self.dims.n_objectives]
        if int(state["capacity"]) != self.capacity or list(state["dims"]) != dims:
            raise ValueError(f"replay state is for capacity {state['capacity']} and dims "
                             f"{state['dims']}, this buffer has {self.capacity} and {dims}")
        size = int(state["size"])
        for name, store in self._storage.items():
            store.zero_()
            store[:size] = state["data"][name]
        self._size = size
        self._ptr = int(state["ptr"])
        self._generator.set_state(state["generator"])
