"""Human label files: ``log_id`` with ``t_ns`` or ``frame_idx``, and ``yaw_class, pitch_class``.

CSV (with a header) or Parquet. Labels override the logged actions of the frames they match
(``label_source`` = 'label'); they are stored as given (label smoothing is a training option).
"""

from __future__ import annotations

from pathlib import Path

import polars as pl

from pipelines.relabel.errors import LabelFileError

__all__ = ["read_labels", "validate_labels"]

_CLASSES = (-3, 3)


def read_labels(path: str | Path) -> pl.DataFrame:
    """Read and validate a label file (``.csv`` or ``.parquet``/``.pq``)."""
    p = Path(path)
    try:
        if p.suffix.lower() == ".csv":
            df = pl.read_csv(p, infer_schema_length=None)
        elif p.suffix.lower() in (".parquet", ".pq"):
            df = pl.read_parquet(p)
        else:
            raise LabelFileError(f"{p}: label file must be .csv or .parquet, not {p.suffix!r}")
    except (OSError, pl.exceptions.PolarsError) as e:
        raise LabelFileError(f"{p}: cannot read label file: {e}") from None
    return validate_labels(df, source=str(p))


def validate_labels(df: pl.DataFrame, source: str = "labels") -> pl.DataFrame:
    """Check columns, types, class range and duplicates; returns the normalised table.

    The result has ``log_id`` (str), ``frame_idx`` or ``t_ns`` (int64; ``frame_idx`` wins
    where both are given), ``yaw_class`` and ``pitch_class`` (int8 in {-3..3}).
    """
    missing = [c for c in ("log_id", "yaw_class", "pitch_class") if c not in df.columns]
    if missing:
        raise LabelFileError(f"{source}: missing column(s) {missing}")
    key = "frame_idx" if "frame_idx" in df.columns else "t_ns" if "t_ns" in df.columns else None
    if key is None:
        raise LabelFileError(f"{source}: needs a 't_ns' or a 'frame_idx' column")
    out = df.select("log_id", key, "yaw_class", "pitch_class")
    for c in out.columns:
        nulls = out[c].null_count()
        if nulls:
            row = int(out.with_row_index().filter(pl.col(c).is_null())["index"][0])
            raise LabelFileError(
                f"{source}: column {c!r} has {nulls} empty value(s), first at row {row}"
            )
    try:
        out = out.with_columns(
            pl.col("log_id").cast(pl.String),
            pl.col(key).cast(pl.Int64, strict=True),
            pl.col("yaw_class").cast(pl.Int64, strict=True),
            pl.col("pitch_class").cast(pl.Int64, strict=True),
        )
    except pl.exceptions.PolarsError as e:
        raise LabelFileError(f"{source}: non-integer {key}/yaw_class/pitch_class: {e}") from None
    for c in ("yaw_class", "pitch_class"):
        bad = out.with_row_index().filter(~pl.col(c).is_between(*_CLASSES))
        if bad.height:
            r = bad.row(0, named=True)
            raise LabelFileError(f"{source}: {c} = {r[c]} at row {r['index']} is outside {{-3..3}}")
    dup = out.with_row_index().filter(pl.struct("log_id", key).is_duplicated())
    if dup.height:
        r = dup.row(0, named=True)
        raise LabelFileError(f"{source}: log {r['log_id']} {key} {r[key]} labelled more than once")
    return out.with_columns(pl.col("yaw_class").cast(pl.Int8), pl.col("pitch_class").cast(pl.Int8))
