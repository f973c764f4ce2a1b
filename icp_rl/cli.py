"""The ``icp-rl`` command line: ICP on a table, causal state selection on logged
transitions, and the demo.

Examples::

    icp-rl icp data.csv --target Y --env E --json result.json --plot result.png
    icp-rl icp g8.parquet g9.parquet --target Y --env E   # one environment per table
    icp-rl select-state transitions.parquet --env environment --json state.json
    icp-rl select-state buffer.npz --alpha 0.05
    icp-rl select-state train_0.npz train_1.npz    # one environment per source
    icp-rl demo --out demo_output

Exit status: 0 on success, 2 with a one-line message on bad input (a usage error too).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ._argparse import (
    DefaultInt,
    DefaultStr,
    OneLineErrorParser,
    UsageError,
    finite_float,
    given,
    int_at_least,
)
from .cli_sources import (
    PICKLE_SUFFIXES,
    InputError,
    is_parquet,
    is_table,
    load_npz,
    load_sb3_buffer,
    local_minari_dataset,
    read_table,
    table_members,
)

__all__ = ["InputError", "main"]

TRANSITION_COLUMNS = """\
Transition tables (CSV or Parquet), one row per transition:
  obs_<name>        current state variable <name> (one column per state dimension)
  next_obs_<name>   its next value (same names; optional with --no-next: then consecutive
                    rows of an episode are paired)
  action_<name>     action dimensions (optional; entered as covariates by default)
  reward            the reward (--reward to rename)
  <ENV>             environment label (--env)
  episode, terminated, truncated   optional (--episode etc. to rename)
.npz files (loaded with allow_pickle=False) hold D4RL keys: observations, actions,
rewards, next_observations (optional), terminals, timeouts, and environment (one label per
transition, numeric or fixed-width strings) or use --env-label for a single label.
Also: a local Minari dataset id (minari.list_local_datasets(); nothing is downloaded) and
a Stable-Baselines3 replay buffer saved with save_replay_buffer (.pkl: a pickle, read only
with --trust-pickle). Several sources are several environments: each source without its own
environment labels is labelled by --env-label (once per such source, in order) or its name.
Several tables are one table per environment, labelled by --env-label (once per table) or
their file names; a table's own <ENV> column (default: environment) must hold its label.
"""


def _column(df: pd.DataFrame, name: str, what: str) -> str:
    if name not in df.columns:
        raise InputError(f"{what} column {name!r} not found; columns are "
                         f"{', '.join(map(str, df.columns[:20]))}")
    return name


def _write_json(path: str | None, payload: dict) -> None:
    """Strict JSON (no NaN/Infinity tokens: to_dict writes them as strings)."""
    if path:
        text = json.dumps(payload, indent=2, allow_nan=False)
        with open(path, "w") as fh:
            fh.write(text)
        print(f"saved {path}", file=sys.stderr)


def _check_predictors(args: argparse.Namespace, exists=lambda c: None) -> None:
    """--predictors names each column once, neither the target nor the environment."""
    dup = sorted({c for c in args.predictors if args.predictors.count(c) > 1})
    if dup:
        raise InputError(f"--predictors lists {dup} more than once")
    for c in args.predictors:
        exists(c)
    for c, flag, why in ((args.target, "--target", "a variable cannot be its own cause"),
                         (args.env, "--env", "the environment is not a predictor")):
        if c in args.predictors:
            raise InputError(f"--predictors includes the {flag} column {c!r}: {why}")


def _icp_columns(df: pd.DataFrame, args: argparse.Namespace) -> tuple[str, str, list[str]]:
    """Target, environment and predictor columns, each checked against the others."""
    target = _column(df, args.target, "--target")
    env = _column(df, args.env, "--env")
    if target == env:
        raise InputError(f"--target and --env both name column {target!r}; the environment "
                         "labels must be a column of their own")
    if args.predictors:
        _check_predictors(args, lambda c: _column(df, c, "--predictors"))
        return target, env, list(args.predictors)
    predictors = [c for c in df.columns if c not in (target, env)]
    text = [c for c in predictors if not pd.api.types.is_numeric_dtype(df[c])]
    if text:
        raise InputError(f"column(s) {text} are not numeric, and every column but --target "
                         "and --env is a predictor by default; choose numeric ones with "
                         "--predictors")
    if not predictors:
        raise InputError("no predictor columns: the table has only the --target and --env "
                         "columns")
    return target, env, predictors


def cmd_icp(args: argparse.Namespace) -> int:
    from .causal import icp_from_arrays

    if given(args.max_preselected) and not args.preselection:
        raise InputError("--max-preselected applies only with --preselection")
    several = bool(args.more or args.env_label)
    if several or is_parquet(args.data):  # streamed: one pass over record batches
        from ._icp_front import icp_table

        if args.target == args.env:
            raise InputError(f"--target and --env both name column {args.target!r}")
        source = args.data
        if several:  # one table per environment
            source = table_members([args.data, *args.more], args.env_label)
            if args.predictors:
                _check_predictors(args)
        result = icp_table(source, target=args.target, environment=args.env,
                           predictors=args.predictors, batch_rows=args.batch_rows,
                           alpha=args.alpha, test=args.test, max_set_size=args.max_set_size,
                           preselection=args.preselection,
                           max_preselected=args.max_preselected,
                           progress=False if args.quiet else None)
        return _report_icp(result, args)
    df = read_table(args.data)
    target, env, predictors = _icp_columns(df, args)
    result = icp_from_arrays(df[predictors], df[target].to_numpy(), df[env].to_numpy(),
                 alpha=args.alpha, test=args.test, max_set_size=args.max_set_size,
                 preselection=args.preselection, max_preselected=args.max_preselected,
                 progress=False if args.quiet else None)
    return _report_icp(result, args)


def _report_icp(result, args: argparse.Namespace) -> int:
    print(result.summary())
    _write_json(args.json, result.to_dict())
    if args.plot:
        result.plot(path=args.plot)
        print(f"saved {args.plot}", file=sys.stderr)
    return 0


def _transitions_from_npz(path: str, env_label, unlabelled_ok: bool = False):
    """(table, labels); labels is None for an unlabelled file when ``unlabelled_ok``."""
    from .rl.adapters import from_d4rl

    arrays = load_npz(path)
    labels = arrays.pop("environment", None)
    if labels is not None and env_label is not None:
        raise InputError(f"{path} has an 'environment' array, so --env-label {env_label!r} "
                         "would be ignored; drop one of them")
    if labels is None and env_label is None and not unlabelled_ok:
        raise InputError(f"{path} has no 'environment' array; pass --env-label")
    missing = sorted({"observations", "actions", "rewards"} - set(arrays))
    if missing:
        raise InputError(f"{path} lacks the array(s) {missing} (has {sorted(arrays)})")
    table = from_d4rl(arrays, environment="_")
    if labels is None:
        return table, None if env_label is None else np.full(len(table), env_label,
                                                             dtype=object)
    if labels.ndim != 1:
        raise InputError(f"{path}: 'environment' must be one label per transition, got "
                         f"shape {labels.shape}")
    if len(labels) != len(table):
        raise InputError(f"{path}: 'environment' has {len(labels)} labels for "
                         f"{len(table)} transitions (use next_observations, or label "
                         "the transitions, not the rows)")
    return table, labels


def _transitions_from_table(path: str, args: argparse.Namespace):
    df = read_table(path)
    return _table_from_frame(df, args, _column(df, args.env, "--env")), None


def _table_from_frame(df: pd.DataFrame, args: argparse.Namespace, env: str):
    """A TransitionTable from a table's columns, named by the layout options."""
    from .rl.adapters import from_dataframe

    _column(df, args.reward, "--reward")
    # Columns named by an option are never also state or action columns by their prefix
    # (e.g. --reward obs_score).
    named = {args.reward, env} | {c for c in (args.episode, args.terminated, args.truncated)
                                  if c in df.columns}
    states = [c[len(args.obs_prefix):] for c in df.columns if c.startswith(args.obs_prefix)
              and not c.startswith(args.next_prefix) and c not in named]
    if not states:
        raise InputError(f"no state columns: expected columns named {args.obs_prefix}<name>")
    next_cols = [f"{args.next_prefix}{s}" for s in states]
    missing = [c for c in next_cols if c not in df.columns]
    if missing and not args.no_next:
        raise InputError(f"missing next-state column(s) {missing}; add them or pass --no-next")
    if args.no_next:
        present = [c for c in next_cols if c in df.columns]
        if present:
            raise InputError(f"--no-next pairs consecutive rows, but the table has next-state "
                             f"column(s) {present}; drop --no-next to use them")
    actions = [c for c in df.columns if c.startswith(args.action_prefix) and c not in named]
    renamed = df.rename(columns={f"{args.obs_prefix}{s}": s for s in states})
    table = from_dataframe(
        renamed, state_columns=states, action_columns=actions, reward_column=args.reward,
        next_state_columns=None if args.no_next else next_cols, environment_column=env,
        episode_column=args.episode if args.episode in df.columns else None,
        terminated_column=args.terminated if args.terminated in df.columns else None,
        truncated_column=args.truncated if args.truncated in df.columns else None)
    return table


_TABLE_OPTIONS = ("env", "obs_prefix", "next_prefix", "action_prefix", "reward", "episode",
                  "terminated", "truncated")


_OWN_LABELS = "labelled by the table's --env column"


def _read_source(path: str, env_label, args: argparse.Namespace):
    """One source: (table, labels per transition, None when the source has none, or
    _OWN_LABELS when the table carries them)."""
    from .rl.adapters import from_minari, from_sb3_replay_buffer

    lower = path.lower()
    if lower.endswith(".npz"):
        return _transitions_from_npz(path, env_label, unlabelled_ok=True)
    if lower.endswith(PICKLE_SUFFIXES):
        buffer = load_sb3_buffer(path, args.trust_pickle)
        return from_sb3_replay_buffer(buffer, environment="_"), None
    if is_table(path) or Path(path).exists():
        if not args.env:
            raise InputError("--env COLUMN is required for CSV/Parquet transitions")
        table, _ = _transitions_from_table(path, args)
        return table, _OWN_LABELS
    dataset = local_minari_dataset(path)
    if dataset is not None:
        return from_minari(dataset, environment="_"), None
    raise InputError(f"{path}: no such file, and no local Minari dataset of that id")


def _source_name(path: str) -> str:
    p = Path(path)
    return p.name.split(".")[0] if p.suffix else path


def _read_sources(args: argparse.Namespace):
    """All sources as one table with one environment label per transition."""
    from .rl import TransitionTable

    paths = [args.data, *args.more]
    kinds = {"table" if is_table(p) else "other" for p in paths}
    if "table" not in kinds:
        misplaced = [f"--{o.replace('_', '-')}" for o in _TABLE_OPTIONS
                     if given(getattr(args, o))] + (["--no-next"] if args.no_next else [])
        if misplaced:
            verb = "applies" if len(misplaced) == 1 else "apply"
            raise InputError(f"{', '.join(misplaced)} {verb} to CSV/Parquet tables only, not "
                             f"to {', '.join(map(repr, paths))}")
    env_labels = list(args.env_label or [])
    if len(paths) == 1:
        if len(env_labels) > 1:
            raise InputError("--env-label was given more than once for one source")
        if env_labels and "table" in kinds:
            raise InputError("--env-label is for sources without labels; a CSV/Parquet table "
                             "is labelled by its --env column")
        table, labels = _read_source(paths[0], env_labels[0] if env_labels else None, args)
        if labels is _OWN_LABELS:
            return table, None
        if labels is None:
            raise InputError(f"{paths[0]} has no environment labels; pass --env-label (and "
                             "more sources, one per environment), or label each transition")
        return table, labels
    read = [_read_source(p, None, args) for p in paths]
    unlabelled = [p for p, (_, lab) in zip(paths, read) if lab is None]
    if env_labels and len(env_labels) != len(unlabelled):
        raise InputError(f"--env-label was given {len(env_labels)} time(s) for "
                         f"{len(unlabelled)} source(s) without environment labels "
                         f"({', '.join(unlabelled) or 'none'})")
    names = env_labels or [_source_name(p) for p in unlabelled]
    if len(set(names)) < len(names):
        raise InputError(f"sources would share an environment label ({names}); give each "
                         "its own with --env-label")
    tables, labels, next_name = [], [], iter(names)
    for table, lab in read:
        tables.append(table)
        labels.append(np.full(len(table), next(next_name), dtype=object) if lab is None
                      else np.asarray(lab, dtype=object))
    try:
        table = TransitionTable.concatenate(tables)
    except ValueError as exc:
        raise InputError(f"the sources do not fit together: {exc}") from None
    return table, np.concatenate(labels)


def _layout(args: argparse.Namespace, env: str):
    """The ``TransitionLayout`` of the table options, with environment column ``env``."""
    from .rl.layout import TransitionLayout

    return TransitionLayout(
        obs_prefix=str(args.obs_prefix), next_prefix=str(args.next_prefix),
        action_prefix=str(args.action_prefix), reward=str(args.reward), environment=env,
        episode=str(args.episode), terminated=str(args.terminated),
        truncated=str(args.truncated))


def _table_sources(paths: list[str], args: argparse.Namespace):
    """Several tables, one per environment: their moments in one pass, or (for --no-next
    and --every, which need the rows) one TransitionTable per environment."""
    from .io.kinds import open_source
    from .io.mapping_source import member_frame
    from .rl.logged import transition_moments

    if len(paths) > sum(is_table(p) for p in paths):
        raise InputError("tables (CSV/Parquet) and other sources (.npz, .pkl, Minari ids) "
                         "cannot be mixed; convert them to one kind first")
    env = str(args.env or "environment")
    members = table_members(paths, args.env_label)
    if not args.no_next and args.every == 1:  # streamed, memory bounded by --batch-rows
        return transition_moments(members, layout=_layout(args, env),
                                  batch_rows=args.batch_rows)
    tables = {}
    for label, member in members.items():
        src = open_source(member)
        columns = [c for c in src.column_names if c != env] + [env]
        tables[label] = _table_from_frame(member_frame(label, src, env, columns), args, env)
    return tables


def cmd_select_state(args: argparse.Namespace) -> int:
    from .abstractions import select_causal_state

    paths = [args.data, *args.more]
    labels = None
    if len(paths) > 1 and any(is_table(p) for p in paths):
        table = _table_sources(paths, args)
    elif (not args.more and is_parquet(args.data) and not args.no_next and args.every == 1
            and not args.env_label):
        from .rl.logged import transition_moments

        if not args.env:
            raise InputError("--env COLUMN is required for CSV/Parquet transitions")
        # streamed: one pass over record batches, memory bounded by --batch-rows
        table = transition_moments(args.data, layout=_layout(args, args.env),
                                   batch_rows=args.batch_rows)
    else:
        table, labels = _read_sources(args)
    result = select_causal_state(table, alpha=args.alpha, environments=labels,
                                 max_set_size=args.max_set_size, test=args.test,
                                 actions=args.actions, every=args.every,
                                 on_rejected=args.on_rejected, method=args.method,
                                 bonferroni=args.bonferroni,
                                 progress=False if args.quiet else None)
    print(result.summary())
    print("graph edges (parent -> target, p-value, found by):")
    for u, v, a in result.graph.edges(data=True):
        print(f"  {u} -> {v}  p={a['pvalue']:.3g}  ({a.get('source', 'icp')})")
    if not result.complete:
        print(f"INCOMPLETE: unresolved target(s) {', '.join(result.unresolved)}; their "
              f"parents come from --on-rejected {result.on_rejected}", file=sys.stderr)
    _write_json(args.json, result.to_dict())
    if args.plot:
        result.plot(path=args.plot)
        print(f"saved {args.plot}", file=sys.stderr)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_linear_demo

    return run_linear_demo(args.out, args.seeds, args.quiet)


def _add_test_options(p: argparse.ArgumentParser) -> None:
    """``--alpha``, ``--test`` and ``--max-set-size``: the options of every ICP search."""
    p.add_argument("--alpha", type=finite_float, default=0.05)
    p.add_argument("--test", default="approximate",
                   choices=["approximate", "normal", "exact", "robust"])
    p.add_argument("--max-set-size", type=int_at_least(0), default=None)


def _add_output_options(p: argparse.ArgumentParser, json_help: str, plot_help: str) -> None:
    """``--batch-rows``, ``--json``, ``--plot`` and ``--quiet`` (the last options)."""
    p.add_argument("--batch-rows", type=int_at_least(1), default=None,
                   help="Parquet: rows per record batch (bounds memory; default 65536)")
    p.add_argument("--json", metavar="OUT", help=json_help)
    p.add_argument("--plot", metavar="OUT", help=plot_help)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_icp_command(sub: argparse._SubParsersAction) -> None:
    """``icp-rl icp``: ICP on a CSV/Parquet table."""
    p = sub.add_parser("icp", help="invariant causal prediction on a CSV/Parquet table",
                       formatter_class=argparse.RawTextHelpFormatter,
                       epilog="Example:\n  icp-rl icp data.csv --target Y --env E "
                              "--json out.json --plot out.png\n  icp-rl icp g8.parquet "
                              "g9.parquet --target Y --env E   # one environment per table")
    p.add_argument("data", help="CSV or Parquet file (or a directory or glob of Parquet "
                                "files, streamed), one row per observation")
    p.add_argument("more", nargs="*", metavar="TABLE", default=[],
                   help="more tables: then each table is one environment")
    p.add_argument("--target", required=True, help="response column")
    p.add_argument("--env", required=True,
                   help="environment column (of several tables: the column their labels "
                        "become)")
    p.add_argument("--env-label", action="append",
                   help="label of each table, once per table, in order (default: the file "
                        "names)")
    p.add_argument("--predictors", nargs="+", help="predictor columns (default: the rest)")
    _add_test_options(p)
    p.add_argument("--preselection", choices=["lasso", "stability", "boosting"])
    p.add_argument("--max-preselected", type=int_at_least(1), default=DefaultInt(8),
                   help="with --preselection (default 8)")
    _add_output_options(p, "save the result (ICPResult.to_dict)",
                        "save p-values and intervals (PNG)")
    p.set_defaults(func=cmd_icp)


def _add_state_sources(s: argparse.ArgumentParser) -> None:
    """The sources of ``select-state`` and how their environments are labelled."""
    s.add_argument("data", help="transitions: CSV, Parquet (a file, directory or glob, "
                                "streamed), .npz, a Stable-Baselines3 buffer (.pkl) or a "
                                "local Minari dataset id")
    s.add_argument("more", nargs="*", metavar="SOURCE", default=[],
                   help="more sources (tables, .npz, .pkl, Minari ids), one environment "
                        "each")
    s.add_argument("--env", help="environment column (CSV/Parquet; of several tables: the "
                                 "column their labels become, default environment)")
    s.add_argument("--env-label", action="append",
                   help="label of a source without environment labels (once per such "
                        "source, in order; default: the source's name)")
    s.add_argument("--trust-pickle", action="store_true",
                   help="allow reading .pkl replay buffers (unpickling runs code: only "
                        "for files you made)")


def _add_state_search_options(s: argparse.ArgumentParser) -> None:
    """How ``select-state`` searches: the tests, actions, method and thinning."""
    _add_test_options(s)
    s.add_argument("--actions", default="covariate", choices=["covariate", "candidate",
                                                              "ignore"])
    s.add_argument("--on-rejected", default="significant",
                   choices=["significant", "keep_all", "skip", "raise"],
                   help="parents of a target whose invariant model is rejected or not "
                        "identified (default: significant)")
    s.add_argument("--method", default="icp", choices=["icp", "ias"],
                   help="parents by ICP or ancestors by invariant ancestry search")
    s.add_argument("--bonferroni", default="calls", choices=["calls", "paper"],
                   help="alpha / (state_dim + 1) per search (default), or the paper's "
                        "alpha / state_dim")
    s.add_argument("--every", type=int_at_least(1), default=1,
                   help="keep every k-th step per episode")


def _add_layout_options(s: argparse.ArgumentParser) -> None:
    """The column names of transition tables (``TransitionLayout``) and ``--no-next``."""
    s.add_argument("--obs-prefix", default=DefaultStr("obs_"))
    s.add_argument("--next-prefix", default=DefaultStr("next_obs_"))
    s.add_argument("--action-prefix", default=DefaultStr("action_"))
    s.add_argument("--reward", default=DefaultStr("reward"))
    s.add_argument("--episode", default=DefaultStr("episode"))
    s.add_argument("--terminated", default=DefaultStr("terminated"))
    s.add_argument("--truncated", default=DefaultStr("truncated"))
    s.add_argument("--no-next", action="store_true",
                   help="no next_obs_ columns: pair consecutive rows of each episode")


def _add_select_state_command(sub: argparse._SubParsersAction) -> None:
    """``icp-rl select-state``: causal state variables from logged transitions."""
    s = sub.add_parser("select-state", help="causal state variables from logged transitions",
                       formatter_class=argparse.RawTextHelpFormatter,
                       epilog=TRANSITION_COLUMNS + "\nExample:\n  icp-rl select-state "
                              "log.parquet --env environment --json state.json")
    _add_state_sources(s)
    _add_state_search_options(s)
    _add_layout_options(s)
    _add_output_options(s, "save the result (CausalStateResult.to_dict)",
                        "save the causal graph (PNG)")
    s.set_defaults(func=cmd_select_state)


def _add_demo_command(sub: argparse._SubParsersAction) -> None:
    """``icp-rl demo``: the paper's linear experiment at a small size."""
    d = sub.add_parser("demo", help="the paper's linear experiment at a small size "
                                    "(same as make demo)")
    d.add_argument("--out", default="demo_output")
    d.add_argument("--seeds", type=int_at_least(1), default=0, help="seeds (default 5)")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    """The ``icp-rl`` parser: the ``icp``, ``select-state`` and ``demo`` subcommands."""
    parser = OneLineErrorParser(
        prog="icp-rl", description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawTextHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineErrorParser)
    _add_icp_command(sub)
    _add_select_state_command(sub)
    _add_demo_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except (InputError, ValueError, TypeError, KeyError, OSError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"icp-rl: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
