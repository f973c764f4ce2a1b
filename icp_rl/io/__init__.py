"""Table inputs, recognised once and read in one pass: Parquet in record batches, Dask per
partition, DataFrames in chunks, mappings ``{environment: table}`` member by member.

[`open_source`][icp_rl.io.open_source] recognises an input (the kinds and their order
are in [`icp_rl.io.kinds`][icp_rl.io.kinds]) and returns a
[`DataSource`][icp_rl.io.DataSource]: its column names, a description for messages,
per-environment moments of named columns in one pass
([`SourceMoments`][icp_rl.io.SourceMoments]; the linear ICP tests run on those)
and, where the data allow, its rows as a DataFrame. pyarrow (the ``io`` extra) and dask
(the ``dask`` extra) are imported only when a source of theirs is read.
"""

from .accumulate import SourceMoments
from .dask_source import DaskSource
from .frame_source import FrameSource
from .kinds import (
    SourceKind,
    open_source,
    recognise,
    register_source_kind,
    source_kinds,
    unregister_source_kind,
)
from .mapping_source import MappingSource
from .parquet import ParquetSource
from .source import DataSource
from .sources import column_names, describe_source, is_table_source, source_moments

__all__ = ["DataSource", "DaskSource", "FrameSource", "MappingSource", "ParquetSource",
           "SourceKind", "SourceMoments", "column_names", "describe_source",
           "is_table_source", "open_source", "recognise", "register_source_kind",
           "source_kinds", "source_moments", "unregister_source_kind"]
