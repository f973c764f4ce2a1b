"""Reinforcement-learning adapters: replay buffers and logged datasets to transition tables."""

from .transitions import TransitionTable, one_hot_actions

__all__ = ["TransitionTable", "one_hot_actions"]
