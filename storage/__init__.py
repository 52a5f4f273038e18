"""The Parquet lake: the only code that knows its paths and partitioning."""

from storage.errors import LakeError, SchemaError
from storage.lake import Lake, PartitionWriter, Transaction, conform
from storage.schemas import TABLES, TableSpec, schema_of, spec_of

__all__ = [
    "Lake",
    "LakeError",
    "PartitionWriter",
    "SchemaError",
    "TABLES",
    "TableSpec",
    "Transaction",
    "conform",
    "schema_of",
    "spec_of",
]
