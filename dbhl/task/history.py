"""A batched, fixed-length history of one observation term: (num_envs, length, dim), oldest first.

`data[:, 0]` is the oldest step and `data[:, -1]` the newest, so `flat()` lays one world's row out
as [x_{t-H+1}, ..., x_t] (the paper's q_{t-3:t}). A world whose history was reset holds no value
from its previous episode: the next push (or the `fill` given to `reset`) writes the same value
into every step of its history. Everything is masked tensor arithmetic: no loop over worlds and no
host synchronisation, on any device.
"""

from __future__ import annotations

import torch

from dbhl.errors import DbhlError


def env_mask(ids: torch.Tensor | None, num_envs: int, device: torch.device) -> torch.Tensor:
    """(num_envs,) bool mask of `ids`: None = every world, a bool mask, or integer indices."""
    if ids is None:
        return torch.ones(num_envs, dtype=torch.bool, device=device)
    ids = torch.as_tensor(ids, device=device)
    if ids.dtype == torch.bool:
        if ids.shape != (num_envs,):
            raise DbhlError(f"reset mask has shape {tuple(ids.shape)}; allowed: ({num_envs},)")
        return ids
    mask = torch.zeros(num_envs, dtype=torch.bool, device=device)
    mask[ids.long()] = True
    return mask


class HistoryBuffer:
    """The last `length` values of a (num_envs, dim) quantity, oldest first."""

    def __init__(self, num_envs: int, length: int, dim: int, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32) -> None:
        if num_envs < 1 or length < 1 or dim < 1:
            raise DbhlError(f"history of shape ({num_envs}, {length}, {dim}); allowed: all >= 1")
        self.num_envs, self.length, self.dim = num_envs, length, dim
        self.device, self.dtype = torch.device(device), dtype
        self._data = torch.zeros(num_envs, length, dim, device=self.device, dtype=dtype)
        # Worlds whose next push fills their whole history; every world starts that way.
        self._pending = torch.ones(num_envs, dtype=torch.bool, device=self.device)

    @property
    def data(self) -> torch.Tensor:
        """(num_envs, length, dim), oldest step first. Read-only by convention."""
        return self._data

    def _check(self, x: torch.Tensor, rows: int | None = None) -> torch.Tensor:
        rows = self.num_envs if rows is None else rows
        if x.shape != (rows, self.dim):
            raise DbhlError(f"history value has shape {tuple(x.shape)}; "
                            f"allowed: ({rows}, {self.dim})")
        return x.to(device=self.device, dtype=self.dtype)

    def push(self, x: torch.Tensor) -> None:
        """Append the newest value (num_envs, dim), dropping the oldest.

        Worlds reset without a fill since the last push get `x` in every step instead.
        """
        x = self._check(x)
        shifted = torch.cat((self._data[:, 1:], x[:, None]), dim=1)
        fill = x[:, None].expand(-1, self.length, -1)
        self._data = torch.where(self._pending[:, None, None], fill, shifted)
        self._pending.zero_()

    def reset(self, ids: torch.Tensor | None = None, fill: torch.Tensor | None = None) -> None:
        """Forget the history of some worlds (None = all; integer ids or a bool mask).

        With `fill` ((len(ids), dim), (num_envs, dim) for a mask/None, or (dim,)) their whole
        history becomes that value now; without it, the next `push` fills it.
        """
        mask = env_mask(ids, self.num_envs, self.device)
        if fill is None:
            self._pending |= mask
            return
        fill = torch.as_tensor(fill, device=self.device, dtype=self.dtype)
        if fill.ndim == 1:
            fill = fill.expand(self.num_envs, -1)
        elif ids is not None and torch.as_tensor(ids).dtype != torch.bool:
            full = self._data[:, -1].clone()
            full[torch.as_tensor(ids, device=self.device).long()] = self._check(fill, len(fill))
            fill = full
        fill = self._check(fill)
        self._data = torch.where(mask[:, None, None], fill[:, None].expand(-1, self.length, -1),
                                 self._data)
        self._pending &= ~mask

    def flat(self) -> torch.Tensor:
        """(num_envs, length * dim): each world's history, oldest step first."""
        return self._data.reshape(self.num_envs, self.length * self.dim)
