"""The per-environment moments of logged transitions: what linear MISA reads.

[`TransitionMoments`][icp_rl.rl.TransitionMoments] is what every reader of logged
transitions returns (tables, frames and files in [`icp_rl.rl.logged`][icp_rl.rl.logged],
episodes in [`icp_rl.rl.episodes`][icp_rl.rl.episodes]), so it sits below all of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..causal.moments import EnvironmentMoments
from ..io.accumulate import PartialMoments, SourceMoments
from .transitions import TransitionTable

__all__ = ["TransitionMoments"]


@dataclass(frozen=True)
class TransitionMoments:
    """Per-environment moments of ``[state, actions, reward, next state]``.

    Attributes
    ----------
    stats : SourceMoments
        The moments, with columns ``obs_<name>..., action_<name>..., reward,
        next_obs_<name>...``, the environment labels and the accounting.
    state_names, action_names : tuple of str
    """

    stats: SourceMoments
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    #: The in-memory table the moments were computed from (None when streamed): its rows
    #: let ICP refit ill-conditioned sets by QR without a copy of the data.
    table: TransitionTable | None = field(default=None, repr=False, compare=False)

    @property
    def labels(self) -> tuple:
        return self.stats.labels

    @property
    def n(self) -> int:
        return self.stats.n

    @property
    def accounting(self) -> dict[str, int]:
        return dict(self.stats.accounting)

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    def state_columns(self) -> list[int]:
        return list(range(self.state_dim))

    def action_columns(self) -> list[int]:
        return list(range(self.state_dim, self.state_dim + self.action_dim))

    def reward_column(self) -> int:
        return self.state_dim + self.action_dim

    def next_column(self, name: str) -> int:
        return self.reward_column() + 1 + self.state_names.index(name)

    def merge(self, other: TransitionMoments) -> TransitionMoments:
        """Both sources' transitions (e.g. one Minari dataset per environment); labels
        they share are the same environment. Exact."""
        if (other.state_names, other.action_names) != (self.state_names, self.action_names):
            raise ValueError("cannot merge moments of different state or action names: "
                             f"{self.state_names}/{self.action_names} vs "
                             f"{other.state_names}/{other.action_names}")
        a, b = self.stats, other.stats
        part = PartialMoments(list(a.labels), list(a.moments.per_environment), a.n).merge(
            PartialMoments(list(b.labels), list(b.moments.per_environment), b.n))
        accounting = dict(a.accounting)
        for k, v in b.accounting.items():
            accounting[k] = accounting.get(k, 0) + int(v)
        stats = SourceMoments(EnvironmentMoments(tuple(part.per_label)), a.columns,
                              tuple(part.labels), accounting)
        return TransitionMoments(stats, self.state_names, self.action_names)
