"""The column layout of logged transitions in files and DataFrames (the CLI's layout).

One row per transition: ``obs_<name>`` for each state variable, ``next_obs_<name>`` for
its next value, ``action_<name>`` for each action dimension (numbers, entered as they
are: one-hot encode discrete actions first, as
[`TransitionTable.to_dataframe`][icp_rl.rl.TransitionTable.to_dataframe]
does), ``reward``, ``environment`` (the label), and optionally ``episode``,
``terminated`` and ``truncated``. Every name can be changed through
[`TransitionLayout`][icp_rl.rl.TransitionLayout].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["TransitionLayout", "ResolvedLayout"]


@dataclass(frozen=True)
class ResolvedLayout:
    """The columns of one source in a [`TransitionLayout`][icp_rl.rl.TransitionLayout]."""

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    obs_columns: tuple[str, ...]
    action_columns: tuple[str, ...]
    reward_column: str
    next_columns: tuple[str, ...]
    environment_column: str
    episode_column: str | None
    terminated_column: str | None
    truncated_column: str | None

    @property
    def moment_columns(self) -> tuple[str, ...]:
        """``[state, actions, reward, next state]``: the columns linear MISA needs."""
        return (self.obs_columns + self.action_columns + (self.reward_column,)
                + self.next_columns)

    @property
    def flag_columns(self) -> tuple[str, ...]:
        return tuple(c for c in (self.terminated_column, self.truncated_column) if c)


@dataclass(frozen=True)
class TransitionLayout:
    """Column names of logged transitions (defaults: the CLI's layout).

    Parameters
    ----------
    obs_prefix, next_prefix, action_prefix : str
        ``obs_<name>``, ``next_obs_<name>``, ``action_<name>``.
    reward, environment : str
        The reward and environment-label columns (both required).
    episode, terminated, truncated : str
        Optional columns, used where present.

    Examples
    --------
    >>> layout = TransitionLayout()
    >>> cols = ["obs_x", "obs_v", "action_push", "reward", "next_obs_x", "next_obs_v",
    ...         "environment"]
    >>> r = layout.resolve(cols)
    >>> r.state_names, r.action_names, r.moment_columns[-2:]
    (('x', 'v'), ('push',), ('next_obs_x', 'next_obs_v'))
    >>> layout.resolve(["obs_x", "reward", "environment"])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: the data has no next-state column(s) ['next_obs_x'] for the state ...
    """

    obs_prefix: str = "obs_"
    next_prefix: str = "next_obs_"
    action_prefix: str = "action_"
    reward: str = "reward"
    environment: str = "environment"
    episode: str = "episode"
    terminated: str = "terminated"
    truncated: str = "truncated"

    def describe(self) -> str:
        return (f"{self.obs_prefix}<name>, {self.next_prefix}<name>, "
                f"{self.action_prefix}<name>, {self.reward}, {self.environment} [, "
                f"{self.episode}, {self.terminated}, {self.truncated}]")

    def resolve(self, columns: Sequence[Any], where: str = "the data") -> ResolvedLayout:
        """Match column names to the layout; ValueError listing expected and found names."""
        cols = [str(c) for c in columns]
        found = f"; expected the layout {self.describe()}; found columns {_short(cols)}"
        states = [c[len(self.obs_prefix):] for c in cols if c.startswith(self.obs_prefix)
                  and not c.startswith(self.next_prefix)]
        if not states:
            raise ValueError(f"{where} has no state columns ({self.obs_prefix}<name>){found}")
        missing = [f"{self.next_prefix}{s}" for s in states
                   if f"{self.next_prefix}{s}" not in cols]
        if missing:
            lonely = [self.obs_prefix + s for s in states
                      if self.next_prefix + s in missing]
            raise ValueError(f"{where} has no next-state column(s) {missing} for the state "
                             f"column(s) {lonely}{found}")
        extra = [c for c in cols if c.startswith(self.next_prefix)
                 and c[len(self.next_prefix):] not in states]
        if extra:
            wanted = [self.obs_prefix + c[len(self.next_prefix):] for c in extra]
            raise ValueError(f"{where} has next-state column(s) {extra} without the state "
                             f"column(s) {wanted}{found}")
        for name, what in ((self.reward, "reward"), (self.environment, "environment")):
            if name not in cols:
                raise ValueError(f"{where} has no {what} column {name!r}{found}")
        actions = [c[len(self.action_prefix):] for c in cols
                   if c.startswith(self.action_prefix)]
        return ResolvedLayout(
            state_names=tuple(states), action_names=tuple(actions),
            obs_columns=tuple(self.obs_prefix + s for s in states),
            action_columns=tuple(self.action_prefix + a for a in actions),
            reward_column=self.reward,
            next_columns=tuple(self.next_prefix + s for s in states),
            environment_column=self.environment,
            episode_column=self.episode if self.episode in cols else None,
            terminated_column=self.terminated if self.terminated in cols else None,
            truncated_column=self.truncated if self.truncated in cols else None,
        )

    def moment_columns(self, state_names: Sequence[str], action_names: Sequence[str]
                       ) -> list[str]:
        """``[state, actions, reward, next state]`` column names for these variables.

        The columns linear MISA needs, as ``ResolvedLayout.moment_columns`` names them for
        a source in this layout.

        Examples
        --------
        >>> TransitionLayout().moment_columns(["x"], ["a"])
        ['obs_x', 'action_a', 'reward', 'next_obs_x']
        """
        return ([self.obs_prefix + s for s in state_names]
                + [self.action_prefix + a for a in action_names] + [self.reward]
                + [self.next_prefix + s for s in state_names])

    def matches(self, columns: Sequence[Any]) -> bool:
        """Whether the columns are in this layout (without raising)."""
        try:
            self.resolve(columns)
        except ValueError:
            return False
        return True


def _short(cols: list[str], k: int = 20) -> str:
    return str(cols) if len(cols) <= k else f"{cols[:k]} and {len(cols) - k} more"

