"""The paper's linear experiment (Zhang, Lyle et al. 2020, Section 6.1.1), reproduced.

Three training environments of the linear block MDP ``x1' = x1 + e1``, ``x2' = x1 + e2``,
``x3' = x3 + e3``, ``r = x2`` with soft interventions on the noise of x1 and x3; linear MISA
selects the causal state phi(x) from their transitions; least-squares models of the reward,
of the next causal state and of the value (LSTD) are fitted on phi(x) and on all of x; their
errors are measured in test environments with a hard intervention ``x3 := v`` for v up to
far outside the training range. Expected: flat error on phi(x), growing error on x.

Fixes relative to the authors' code: the test buffers hold many transitions (theirs held
one), the Bellman error is ``r + gamma V(x') - V(x)`` (their sign was flipped), and features
are indexed by name, not by position.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm.auto import tqdm

from .._progress import show_progress
from ..abstractions import select_causal_state
from ..abstractions.evaluation import evaluate_linear_models, fit_linear_models
from ..causal.results.base import ResultBase
from ..rl.transitions import TransitionTable

__all__ = ["LinearExperimentConfig", "LinearExperimentResult", "bellman_floor",
           "format_report", "run_linear_experiment"]

METRICS = ("reward_mse", "dynamics_mse", "bellman_mse")


@dataclass(frozen=True)
class LinearExperimentConfig:
    """Sizes of the linear experiment (defaults: the full benchmark)."""

    n_seeds: int = 20
    steps_per_environment: int = 3000
    test_steps: int = 2000
    test_values: tuple[float, ...] = (0.0, 1.0, 10.0, 100.0, 1000.0, 10000.0)
    alpha: float = 0.05
    gamma: float = 0.9
    seed: int = 0

    def __post_init__(self) -> None:
        for name, minimum in (("n_seeds", 1), ("steps_per_environment", 2), ("test_steps", 1),
                              ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                    or value < minimum:
                raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
        if not 0 < self.alpha < 1:
            raise ValueError(f"alpha must lie in (0, 1), got {self.alpha!r}")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma!r}")
        if not self.test_values or not all(np.isfinite(v) for v in self.test_values):
            raise ValueError(f"test_values must be finite numbers, got {self.test_values!r}")

    @classmethod
    def demo(cls) -> LinearExperimentConfig:
        """The small configuration of ``make demo`` (well under a minute)."""
        return cls(n_seeds=5, steps_per_environment=1500, test_steps=1000)


@dataclass
class LinearExperimentResult(ResultBase):
    """Per-seed selections and errors; ``table()``, ``summary()`` and ``plot()`` summarise
    them.

    Attributes
    ----------
    config : LinearExperimentConfig
    selected : list of list of str
        The state selected by linear MISA, per seed.
    errors : dict
        ``errors[abstraction][metric]``: per seed, per test value of x3, the mean squared
        error of the models fitted on ``"phi"`` (the selected state) or ``"all"`` (all of
        x); metrics ``reward_mse``, ``dynamics_mse`` and ``bellman_mse``.
    training_range_x3 : (float, float)
        The range of x3 over all training transitions.
    notes : tuple of str
        What the run wants the reader to know (empty unless given).

    The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]: ``to_frame`` has one row per
    ``(seed, abstraction, x3)``, ``summary_frame`` one per ``(abstraction, x3)``.
    """

    config: LinearExperimentConfig
    selected: list[list[str]] = field(default_factory=list)
    # errors[abstraction][metric] -> array (n_seeds, n_test_values)
    errors: dict[str, dict[str, list[list[float]]]] = field(default_factory=dict)
    training_range_x3: tuple[float, float] = (0.0, 0.0)
    notes: tuple[str, ...] = ()

    def summary_arrays(self) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
        out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
        for abstraction, metrics in self.errors.items():
            out[abstraction] = {}
            for metric, rows in metrics.items():
                a = np.asarray(rows, dtype=float)
                out[abstraction][metric] = (a.mean(axis=0), a.std(axis=0, ddof=1)
                                            if len(a) > 1 else np.zeros(a.shape[1]))
        return out

    def selection_rate(self) -> float:
        """Fraction of seeds whose selected state is exactly {x1, x2}."""
        return float(np.mean([s == ["x1", "x2"] for s in self.selected])) if self.selected \
            else 0.0

    def band(self, abstraction: str, metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mean, 10% and 90% quantiles over seeds, per test value (what the plot draws)."""
        runs = np.asarray(self.errors[abstraction][metric], dtype=float)
        q10, q90 = np.quantile(runs, [0.1, 0.9], axis=0)
        return runs.mean(axis=0), q10, q90

    def table(self) -> str:
        """Markdown table: mean [10%, 90% quantile] over seeds of each error, per value of x3.

        The same summary as the band of ``plot``.
        """
        head = "| x3 := v | " + " | ".join(
            f"{m.replace('_mse', '')} on phi(x) | {m.replace('_mse', '')} on x"
            for m in METRICS) + " |"
        lines = [head, "|" + "---|" * (1 + 2 * len(METRICS))]
        for i, v in enumerate(self.config.test_values):
            cells = []
            for m in METRICS:
                for abstraction in ("phi", "all"):
                    mean, q10, q90 = self.band(abstraction, m)
                    cells.append(f"{mean[i]:.3g} [{q10[i]:.2g}, {q90[i]:.2g}]")
            lines.append(f"| {v:g} | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"config": asdict(self.config), "selected": self.selected,
                "errors": self.errors, "selection_rate": self.selection_rate(),
                "training_range_x3": list(self.training_range_x3)}

    def save(self, path: str) -> None:
        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=1)

    def summary(self) -> str:
        """A readable account: the sizes, the selections and ``table()``.

        Examples
        --------
        >>> print(LinearExperimentResult(LinearExperimentConfig(n_seeds=2)).summary())
        Linear MISA experiment (Zhang, Lyle et al. 2020, Section 6.1.1)
          seeds: 0 of 2   transitions per training environment: 3000, per test environment: 2000
          alpha: 0.05   gamma: 0.9
          not run: no seed has finished
        """
        cfg = self.config
        lines = ["Linear MISA experiment (Zhang, Lyle et al. 2020, Section 6.1.1)",
                 f"  seeds: {len(self.selected)} of {cfg.n_seeds}   transitions per training "
                 f"environment: {cfg.steps_per_environment}, per test environment: "
                 f"{cfg.test_steps}",
                 f"  alpha: {cfg.alpha:g}   gamma: {cfg.gamma:g}"]
        if not self.selected:
            lines.append("  not run: no seed has finished")
        else:
            lo, hi = self.training_range_x3
            lines += [f"  selected exactly {{x1, x2}} in {100 * self.selection_rate():.0f}% "
                      f"of seeds   training range of x3: [{lo:.2f}, {hi:.2f}]",
                      "  mean squared error, mean [10%, 90% quantile] over seeds, in test "
                      "environments x3 := v:"]
            lines += ["  " + row for row in self.table().splitlines()]
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def to_frame(self):
        """One row per seed, abstraction (``"phi"``, ``"all"``) and test value ``x3`` (a
        pandas DataFrame with that index): the errors ``reward_mse``, ``dynamics_mse``,
        ``bellman_mse`` and the seed's ``selected`` state (names joined by ", ")."""
        import pandas as pd

        rows, index = [], []
        for seed, state in enumerate(self.selected):
            for abstraction, metrics in self.errors.items():
                for i, v in enumerate(self.config.test_values):
                    index.append((seed, abstraction, float(v)))
                    rows.append({**{m: float(metrics[m][seed][i]) for m in METRICS},
                                 "selected": ", ".join(state)})
        return pd.DataFrame(rows, columns=[*METRICS, "selected"],
                            index=pd.MultiIndex.from_tuples(
                                index, names=["seed", "abstraction", "x3"]))

    def summary_frame(self):
        """The numbers of ``table()`` and ``plot()``: one row per abstraction and test
        value ``x3``; per metric its mean, 10% and 90% quantiles over seeds (columns
        ``<metric>_mean``, ``<metric>_q10``, ``<metric>_q90``)."""
        import pandas as pd

        columns = [f"{m}_{s}" for m in METRICS for s in ("mean", "q10", "q90")]
        rows, index = [], []
        if self.selected:
            for abstraction in self.errors:
                bands = [self.band(abstraction, m) for m in METRICS]
                for i, v in enumerate(self.config.test_values):
                    index.append((abstraction, float(v)))
                    rows.append([float(b[k][i]) for b in bands for k in range(3)])
        return pd.DataFrame(rows, columns=columns, index=pd.MultiIndex.from_tuples(
            index, names=["abstraction", "x3"]))

    def plot(self, path: str | None = None, *, ax=None):
        """Error against the intervened value of x3, on phi(x) and on x (log scale).

        ``ax``: three Axes (reward, next causal state, value), or None for a new figure;
        ``path`` (the first positional argument, unlike the other results) saves the figure
        there. Returns the Axes.
        """
        from ..causal.plots import finish, pyplot

        v = np.asarray(self.config.test_values)
        if ax is None:
            fig, axes = pyplot().subplots(1, 3, figsize=(12, 3.6))
        else:
            axes = np.ravel(np.asarray(ax, dtype=object))
            if len(axes) != len(METRICS):
                raise ValueError(f"ax must hold {len(METRICS)} Axes (one per metric), got "
                                 f"{len(axes)}")
            fig = axes[0].figure
        titles = {"reward_mse": "reward model", "dynamics_mse": "next causal state",
                  "bellman_mse": "value (Bellman error)"}
        for ax, metric in zip(axes, METRICS):
            for abstraction, colour, label in (("phi", "#2a9d8f", "phi(x) (MISA)"),
                                               ("all", "#e76f51", "all of x")):
                mean, q10, q90 = self.band(abstraction, metric)
                ax.plot(v, mean, marker="o", color=colour, label=label)
                ax.fill_between(v, q10, q90, color=colour, alpha=0.2)
            lo, hi = self.training_range_x3
            ax.axvspan(0.0, max(abs(lo), abs(hi)), color="#dddddd", alpha=0.6,
                       label="|x3| seen in training")
            ax.set_xlim(left=-0.2)
            ax.set_yscale("log")
            ax.set_xscale("symlog", linthresh=1.0)
            ax.set_xlabel("test environment: x3 := v")
            ax.set_title(titles[metric], fontsize=10)
        axes[0].set_ylabel(f"MSE: mean, 10-90% band ({len(self.selected)} seeds)")
        axes[0].legend(fontsize=8)
        return finish(fig, axes, path)


def _collect(env, n_steps: int, seed: int, label) -> TransitionTable:
    from ..rl.adapters import collect_transitions

    return collect_transitions(env, None, n_steps, seed=seed, environment=label)


def run_linear_experiment(config: LinearExperimentConfig | None = None, *,
                          progress: bool = True) -> LinearExperimentResult:
    """Run the experiment; see the module docstring.

    Examples
    --------
    >>> cfg = LinearExperimentConfig(n_seeds=2, steps_per_environment=600, test_steps=200,
    ...                              test_values=(0.0, 1000.0))
    >>> res = run_linear_experiment(cfg, progress=False)
    >>> len(res.selected), sorted(res.errors)
    (2, ['all', 'phi'])
    """
    from ..rl.envs import paper_linear_family, paper_linear_test_env

    cfg = config or LinearExperimentConfig()
    result = LinearExperimentResult(cfg)
    result.errors = {a: {m: [] for m in METRICS} for a in ("phi", "all")}
    seeds = np.random.SeedSequence(cfg.seed).spawn(cfg.n_seeds)
    lo, hi = np.inf, -np.inf
    for child in tqdm(seeds, disable=not show_progress(progress), desc="linear MISA", unit="seed",
                      leave=False):
        rng_seed = int(child.generate_state(1)[0])
        envs = paper_linear_family()
        tables = {label: _collect(env, cfg.steps_per_environment, rng_seed + i, label)
                  for i, (label, env) in enumerate(envs.items())}
        selection = select_causal_state(tables, alpha=cfg.alpha, progress=False)
        result.selected.append(list(selection.state_names))
        train = TransitionTable.concatenate(list(tables.values()))
        lo, hi = min(lo, float(train.observations[:, 2].min())), max(
            hi, float(train.observations[:, 2].max()))
        phi = selection.state_indices
        targets = phi if phi else (0, 1)
        models = {"phi": fit_linear_models(train, phi, targets, gamma=cfg.gamma),
                  "all": fit_linear_models(train, range(train.state_dim), targets,
                                           gamma=cfg.gamma)}
        per_value = {a: {m: [] for m in METRICS} for a in models}
        for j, v in enumerate(cfg.test_values):
            test = _collect(paper_linear_test_env(float(v)), cfg.test_steps,
                            rng_seed + 1000 + j, f"do(x3={v:g})")
            for a, model in models.items():
                for m, value in evaluate_linear_models(model, test).items():
                    per_value[a][m].append(value)
        for a in models:
            for m in METRICS:
                result.errors[a][m].append(per_value[a][m])
    result.training_range_x3 = (lo, hi)
    return result


def bellman_floor(gamma: float, noise_variance: float = 0.25) -> float:
    """Mean squared TD error of the true value function of the paper's linear MDP.

    With ``r = x2``, ``x2' = x1 + e2`` and ``x1' = x1 + e1`` the value is
    ``V(x) = x2 + gamma / (1 - gamma) x1`` and the TD error is
    ``gamma e2 + gamma^2 / (1 - gamma) e1``, whatever the state.

    Examples
    --------
    >>> round(bellman_floor(0.9), 1)
    16.6
    """
    g = float(gamma)
    return ((g * g / (1.0 - g)) ** 2 + g * g) * noise_variance


def format_report(result: LinearExperimentResult, plot_path: str | None = None,
                  seconds: float | None = None) -> str:
    """Markdown report of a run (used by the demo and the benchmark)."""
    cfg = result.config
    sel: dict[str, int] = {}
    for s in result.selected:
        key = "{" + ", ".join(s) + "}"
        sel[key] = sel.get(key, 0) + 1
    lines = [
        f"Seeds: {cfg.n_seeds}; {cfg.steps_per_environment} transitions per training "
        f"environment (3 environments), {cfg.test_steps} per test environment; alpha = "
        f"{cfg.alpha:g} (per ICP call alpha / 4: one share for the reward and each of the 3 "
        f"state variables); gamma = {cfg.gamma:g}."
        + (f" Run time: {seconds:.1f} s." if seconds is not None else ""),
        "",
        "Selected state over seeds: " + ", ".join(f"{k} x{v}" for k, v in sel.items())
        + f" (exactly {{x1, x2}} in {100 * result.selection_rate():.0f}% of seeds).",
        f"Training range of x3: [{result.training_range_x3[0]:.2f}, "
        f"{result.training_range_x3[1]:.2f}].",
        "",
        "Mean squared error, mean [10%, 90% quantile] over seeds, in test environments "
        "x3 := v:",
        "",
        result.table(),
        "",
        "phi(x): only the selected state variables; x: all of x1, x2, x3. Each model is fitted "
        "by least squares on the training transitions. reward: r from the state; dynamics: "
        "the next causal state; bellman: the TD error r + gamma V(x') - V(x) of an LSTD value "
        "model. The Bellman error is not 0 even for the true value function, as x' is random: "
        "the one-step noise carried through V gives it a mean square of "
        "(gamma^2 / (1 - gamma))^2 Var(e1) + gamma^2 Var(e2) = "
        f"{bellman_floor(cfg.gamma):.3g} here (Var(e) = 0.25), and the fitted models sit near "
        "that level. What matters is that phi(x) stays there as v leaves the training range "
        "of x3, while x does not.",
    ]
    if plot_path:
        lines += ["", f"![linear MISA generalisation]({plot_path})"]
    return "\n".join(lines)
