"""One data-in path: ``icp_rl.io.open_source`` recognises every table input once.

Each kind gives the moments of the DataFrame it came from (bit for bit where the rows
reach the accumulator in the same chunks; a Dask frame of several partitions is merged by
a tree and agrees to rounding), a mapping ``{label: table}`` and a Hive-partitioned
directory or Dataset go through ``icp_rl.icp`` to the result of the concatenated frame
with the label column, unsupported inputs get one TypeError listing the kinds, and the
registry takes new kinds.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest

import icp_rl
from icp_rl.io import (
    DataSource,
    FrameSource,
    column_names,
    is_table_source,
    open_source,
    recognise,
    register_source_kind,
    source_kinds,
    source_moments,
    unregister_source_kind,
)

COLUMNS = ["x1", "x2", "x3", "y"]


def environment_frames(seed=0):
    """y = 2 x1 + e; x2 = y + e (shifted in 'k2'), x3 noise; environments shift x1."""
    rng = np.random.default_rng(seed)
    out = {}
    for k, (label, shift) in enumerate([("g8", 0.0), ("h1", 1.5), ("k2", -1.0)]):
        n = 250 + 40 * k
        x1 = rng.normal(size=n) + shift
        y = 2.0 * x1 + rng.normal(size=n)
        out[label] = pd.DataFrame({"x1": x1 + 50.0, "x2": y + rng.normal(size=n) + 2.0 * (
            k == 2), "x3": rng.normal(size=n) * (k + 1), "y": y})
    return out


def concatenated(frames, column="env"):
    return pd.concat([f.assign(**{column: label}) for label, f in frames.items()],
                     ignore_index=True)


@pytest.fixture(scope="module")
def frames():
    return environment_frames()


@pytest.fixture(scope="module")
def files(frames, tmp_path_factory):
    """One Parquet file per environment, a Hive directory, and the concatenated file."""
    pytest.importorskip("pyarrow")
    root = tmp_path_factory.mktemp("open_source")
    per_env = {}
    for label, f in frames.items():
        per_env[label] = str(root / f"{label}.parquet")
        f.to_parquet(per_env[label])
        os.makedirs(root / "hive" / f"env={label}")
        f.to_parquet(root / "hive" / f"env={label}" / "part.parquet")
    concatenated(frames).to_parquet(root / "all.parquet")
    return {"per_env": per_env, "hive": str(root / "hive"), "all": str(root / "all.parquet"),
            "root": root}


def assert_same_moments(got, ref, exact=True):
    assert got.labels == ref.labels and got.columns == ref.columns
    assert got.n == ref.n
    for a, b in zip(got.moments.per_environment, ref.moments.per_environment):
        assert a.n == b.n
        if exact:
            np.testing.assert_array_equal(a.mean, b.mean)
            np.testing.assert_array_equal(a.raw_comoment(), b.raw_comoment())
        else:
            np.testing.assert_allclose(a.mean, b.mean, rtol=1e-14, atol=0)
            scale = np.abs(b.raw_comoment()).max()
            np.testing.assert_allclose(a.raw_comoment(), b.raw_comoment(), rtol=0,
                                       atol=1e-13 * scale)


def reference(frames):
    return open_source(concatenated(frames), environment="env").moments(COLUMNS)


# ------------------------------------------------------------------ moments per kind
def test_every_kind_gives_the_moments_of_its_dataframe(frames, files):
    """Mutation: ``label_codes`` codes every row 0 (mapping/Hive labels lost), or
    ``_copy_columns`` skips a column index (``k`` not advanced): these fail."""
    ds = pytest.importorskip("pyarrow.dataset")
    ref = reference(frames)
    legacy = source_moments(concatenated(frames), COLUMNS, "env")
    assert_same_moments(legacy, ref)
    sources = {
        "parquet file": files["all"],
        "dataset": ds.dataset(files["all"], format="parquet"),
        "mapping of frames": frames,
        "mapping of files": files["per_env"],
        "mapping, mixed": {"g8": frames["g8"], "h1": files["per_env"]["h1"],
                           "k2": ds.dataset(files["per_env"]["k2"], format="parquet")},
        "hive directory": files["hive"],
        "hive dataset": ds.dataset(files["hive"], format="parquet", partitioning="hive"),
    }
    for name, obj in sources.items():
        src = open_source(obj, environment="env")
        assert isinstance(src, DataSource), name
        assert "env" in src.column_names, name
        assert_same_moments(src.moments(COLUMNS), ref)
        assert src.moments(COLUMNS).accounting["read"] == ref.n


def test_dask_frames_agree_to_rounding(frames):
    """One partition is the frame's pass (bit for bit); several merge by a tree (rounding:
    1e-14 relative on means, 1e-13 of the largest entry on co-moments). Mutation: the
    partitions' label dropped in ``partition_moments`` (label not passed on) fails."""
    dask = pytest.importorskip("dask")
    dd = pytest.importorskip("dask.dataframe")
    ref = reference(frames)
    cat = concatenated(frames)
    with dask.config.set(scheduler="threads"):
        one = open_source(dd.from_pandas(cat, npartitions=1), environment="env")
        assert one.kind == "dask"
        assert_same_moments(one.moments(COLUMNS), ref)
        assert_same_moments(open_source(dd.from_pandas(cat, npartitions=4),
                                        environment="env").moments(COLUMNS), ref,
                            exact=False)
        mapping = {k: dd.from_pandas(f, npartitions=1) for k, f in frames.items()}
        assert_same_moments(open_source(mapping, environment="env").moments(COLUMNS), ref)


def test_rows_come_back_as_the_concatenated_frame(frames, files):
    """Mutation: ``MappingSource.to_frame`` without the keys' column, or Parquet
    ``read_pandas`` leaving out the partition values, fails."""
    want = concatenated(frames)
    for obj in (frames, files["per_env"], files["hive"]):
        got = open_source(obj, environment="env").to_frame(["x1", "y", "env"])
        pd.testing.assert_frame_equal(got, want[["x1", "y", "env"]], check_dtype=False)
    assert open_source(frames["g8"]).in_memory and open_source(frames).in_memory
    assert not open_source(files["per_env"]).in_memory


# ------------------------------------------------------------------ through icp_rl.icp
def same_icp(got, ref):
    a, b = got.to_dict(), ref.to_dict()
    a.pop("notes"), b.pop("notes")
    assert a == b


def test_mapping_of_parquet_files_through_icp_equals_the_concatenated_frame(frames, files):
    """Mutation: the mapping's label ignored (every member labelled by its first key)
    fails; so does dropping the ``_is_table_mapping`` kind from ``BUILTIN_KINDS``."""
    ref = icp_rl.icp(concatenated(frames), target="y", environment="env", alpha=0.05)
    assert ref.causal_names == ("x1",)
    got = icp_rl.icp(files["per_env"], target="y", environment="env", alpha=0.05)
    same_icp(got, ref)
    assert got.notes[-1].startswith("read from the mapping of 3 tables ('g8': ")
    assert got.notes[-1].endswith("read 870, kept 870, files 3, batches 3, tables 3")
    exact = icp_rl.icp(frames, target="y", environment="env", test="exact",
                       predictors=["x1", "x2"], covariates=["x3"])
    same_icp(exact, icp_rl.icp(concatenated(frames), target="y", environment="env",
                               test="exact", predictors=["x1", "x2"], covariates=["x3"]))


def test_hive_partitions_through_icp_equal_the_concatenated_frame(frames, files):
    """Mutation: ``hive_partitions`` returning no columns (today's 'has no environment
    column'), or the default predictors keeping partition columns, fails."""
    ds = pytest.importorskip("pyarrow.dataset")
    ref = icp_rl.icp(concatenated(frames), target="y", environment="env")
    for obj in (files["hive"], ds.dataset(files["hive"], format="parquet",
                                          partitioning="hive")):
        same_icp(icp_rl.icp(obj, target="y", environment="env"), ref)
    glob = os.path.join(files["hive"], "env=*", "*.parquet")
    same_icp(icp_rl.icp(glob, target="y", environment="env"), ref)
    # a partition column that is not the environment is a column like any other, used
    # when named: day=<int> directories as a (numeric) predictor
    root = files["root"] / "days"
    for day, (label, f) in enumerate(frames.items()):
        os.makedirs(root / f"day={day}")
        f.assign(env=label).to_parquet(root / f"day={day}" / "part.parquet")
    src = open_source(str(root), environment="env")
    assert src.column_names[-1] == "day" and src.partition_columns == ("day",)
    with_day = concatenated(frames).assign(day=np.repeat([0, 1, 2], [250, 290, 330]))
    same_icp(icp_rl.icp(str(root), target="y", environment="env"), ref)
    same_icp(icp_rl.icp(str(root), target="y", environment="env",
                        predictors=["x1", "x2", "day"]),
             icp_rl.icp(with_day, target="y", environment="env",
                        predictors=["x1", "x2", "day"]))


def test_renamed_environment_column_and_layout(frames):
    """Mutation: ``_environment_name`` ignoring ``layout`` fails."""

    class Layout:
        environment = "site"

    src = open_source(frames, layout=Layout())
    assert src.environment == "site" and src.column_names[-1] == "site"
    assert open_source(frames).column_names[-1] == "environment"
    cat = concatenated(frames, column="site")
    assert_same_moments(source_moments(frames, COLUMNS, "site"),
                        open_source(cat, layout=Layout()).moments(COLUMNS))
    with pytest.raises(ValueError, match="name different columns"):
        open_source(frames, layout=Layout(), environment="env")
    with pytest.raises(ValueError, match="the environment column of the mapping .* is 'site'"):
        src.moments(COLUMNS, environment="env")
    with pytest.raises(ValueError, match="mapping member 'g8' .* has rows labelled .* in "
                                         "its environment column 'x1', not its key 'g8'"):
        open_source(frames, environment="x1").moments(COLUMNS)


# ------------------------------------------------------------------ recognition, errors
def test_unsupported_inputs_get_one_type_error_listing_the_kinds(frames, tmp_path):
    """Mutation: a kind's description left out of ``unsupported_message`` fails."""
    descriptions = [k.description for k in source_kinds()]
    assert len(descriptions) >= 5
    csv = tmp_path / "data.csv"
    concatenated(frames).to_csv(csv)
    for bad in ([1, 2], 3.0, np.zeros((3, 2)), str(csv), {"g8": frames["g8"], "h1": [1.0]}):
        with pytest.raises(TypeError) as info:
            open_source(bad)
        message = str(info.value)
        assert message.startswith(f"cannot read a table from a {type(bad).__name__}; "
                                  "supported: pandas DataFrame, Parquet file")
        assert all(d in message for d in descriptions)
    with pytest.raises(TypeError, match="value for 'h1' is a list, not a table"):
        open_source({"g8": frames["g8"], "h1": [1.0]})
    with pytest.raises(TypeError, match="cannot read a table from a str; supported"):
        icp_rl.icp(str(csv), target="y", environment="env")
    with pytest.raises(ValueError, match="holds no tables"):
        open_source({})
    with pytest.raises(ValueError, match="mapping key None is not an environment label"):
        open_source({None: frames["g8"]})


def test_recognition_order_and_the_legacy_questions(frames, files):
    """Mutation: ``is_table_source`` answering True for mappings (which would reroute
    ``select_causal_state``'s ``{label: buffer}``) fails."""
    ds = pytest.importorskip("pyarrow.dataset")
    names = [k.name for k in source_kinds()][:5]
    assert names == ["dataframe", "parquet", "dataset", "dask", "mapping"]
    assert recognise(frames["g8"]).name == "dataframe"
    assert recognise(files["hive"]).name == "parquet"
    assert recognise(ds.dataset(files["all"])).name == "dataset"
    assert recognise(frames).name == "mapping" and recognise(frames, nested=False) is None
    assert is_table_source(files["all"]) and is_table_source(frames["g8"])
    assert not is_table_source(frames) and not is_table_source([1])
    assert column_names(files["hive"]) == ("x1", "x2", "x3", "y", "env")
    src = open_source(files["all"])
    assert open_source(src) is src and open_source(src, environment="env") is not src


def test_bad_partitions_and_members_name_the_file(frames, tmp_path):
    """Mutation: ``ParquetSource.check`` not checking missing partition values fails."""
    pytest.importorskip("pyarrow")
    os.makedirs(tmp_path / "env=a")
    os.makedirs(tmp_path / "env=__HIVE_DEFAULT_PARTITION__")
    frames["g8"].to_parquet(tmp_path / "env=a" / "p.parquet")
    frames["h1"].to_parquet(tmp_path / "env=__HIVE_DEFAULT_PARTITION__" / "p.parquet")
    with pytest.raises(ValueError, match="__HIVE_DEFAULT_PARTITION__.*partition column 'env' "
                                         "has no value"):
        icp_rl.icp(str(tmp_path), target="y", environment="env")
    text = {"g8": frames["g8"], "h1": frames["h1"].assign(x3="t")}
    with pytest.raises(TypeError, match=r"mapping\['h1'\]: column 'x3' must be numeric"):
        icp_rl.icp(text, target="y", environment="env")


# ------------------------------------------------------------------ the registry
class Logbook:
    """A toy source kind: rows kept as a dict of lists."""

    def __init__(self, rows):
        self.rows = rows


def open_logbook(obj, environment=None, layout=None):
    return FrameSource(pd.DataFrame(obj.rows), environment=environment,
                       name="the logbook", where="logbook")


def test_registered_kind_is_recognised_alone_and_in_a_mapping(frames):
    """Mutation: ``source_kinds`` returning only the built-in kinds fails."""
    cat = concatenated(frames)
    book = Logbook({c: cat[c].tolist() for c in cat.columns})
    with pytest.raises(TypeError, match="cannot read a table from a Logbook"):
        open_source(book)
    kind = register_source_kind("logbook", lambda obj: isinstance(obj, Logbook),
                                open_logbook, description="a Logbook (toy)")
    try:
        assert kind.name == "logbook" and source_kinds()[-1] is kind
        assert recognise(book) is kind and not is_table_source(book)
        src = open_source(book, environment="env")
        assert src.describe() == "the logbook"
        assert_same_moments(src.moments(COLUMNS), reference(frames))
        members = {k: Logbook({c: f[c].tolist() for c in f.columns})
                   for k, f in frames.items()}
        assert_same_moments(source_moments(members, COLUMNS, "env"), reference(frames))
        same_icp(icp_rl.icp(members, target="y", environment="env"),
                 icp_rl.icp(cat, target="y", environment="env"))
        with pytest.raises(TypeError, match=r"supported: .*a Logbook \(toy\)"):
            open_source(object())
        with pytest.raises(ValueError, match="registered already"):
            register_source_kind("logbook", bool, open_logbook)
        with pytest.raises(ValueError, match="built-in source kind"):
            register_source_kind("parquet", bool, open_logbook)
        with pytest.raises(TypeError, match="opener must be callable"):
            register_source_kind("other", bool, None)
        register_source_kind("logbook", lambda obj: isinstance(obj, Logbook),
                             lambda obj, **kw: obj.rows, replace=True)
        with pytest.raises(TypeError, match="returned a dict, not an icp_rl.io.DataSource"):
            open_source(book)
    finally:
        unregister_source_kind("logbook")
    assert recognise(book) is None
    with pytest.raises(ValueError, match="no registered source kind 'logbook'"):
        unregister_source_kind("logbook")


def test_kinds_that_name_their_classes_are_recognised_without_predicates():
    """A kind registered with ``types=`` is found by ``type(obj)`` before any predicate
    runs (the TransitionTables of select_causal_state skip the Parquet and Dask probes);
    a subclass still goes through the predicates. Mutation: drop the type look-up in
    ``recognise`` and the first assertion fails (the predicate is called)."""
    from icp_rl.io import FrameSource
    from icp_rl.io.kinds import recognise, register_source_kind, unregister_source_kind

    calls = []

    class Logbook:
        pass

    class Diary(Logbook):
        pass

    def predicate(obj):
        calls.append(type(obj).__name__)
        return isinstance(obj, Logbook)

    kind = register_source_kind(
        "logbook_by_type", predicate,
        lambda obj, environment, layout: FrameSource(pd.DataFrame({"x": [1.0]})),
        types=(Logbook,))
    try:
        assert recognise(Logbook()) is kind and calls == []
        assert recognise(Diary()) is kind and calls == ["Diary"]
    finally:
        unregister_source_kind("logbook_by_type")
    assert recognise(Logbook()) is None
    with pytest.raises(TypeError, match="types must be a tuple of classes"):
        register_source_kind("bad_types", predicate, lambda *a, **k: None, types=("x",))
