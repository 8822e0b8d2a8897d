"""Reading a run's files, checked: :func:`read_results_csv` (against the file's
:class:`~e2m2.runs.schema.CsvSchema`), :func:`read_results_json` (one JSON object),
:func:`read_config` (``config.json``) and :func:`is_complete` (``run.json``).

A file that is cut off, empty, lacking a column, holding a value that is not a number where one
is due, or holding another run's rows is a :class:`~e2m2.runs.schema.ResultsFileError`
(:func:`file_error`): one line naming the file, the line or column, and what was expected.
:func:`check_same_run` is the same one-run check for the rows handed to a writer.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from e2m2.runs.schema import (
    CONFIG_FILE,
    RUN_FILE,
    RUN_KEY,
    CsvSchema,
    ResultsFileError,
    weight_and_return_columns,
)


def _describe_run(key: Mapping[str, Any]) -> str:
    if all(col in key for col in RUN_KEY):
        return f"{key['env']}/{key['method']}/seed{key['seed']}"
    return ", ".join(f"{col}={key[col]!r}" for col in RUN_KEY if col in key)


def _cell(value: Any) -> Any:
    """A cell of a frame as a plain Python value (for messages)."""
    return value.item() if isinstance(value, np.generic) else value


def _other_run(frame: pd.DataFrame, key: Mapping[str, Any]) -> tuple[str, int] | None:
    """``(column, position)`` of the first row of ``frame`` whose :data:`RUN_KEY` value
    differs from ``key``'s (the columns ``key`` lacks: from the first row's), or None."""
    if frame.empty:
        return None
    for col in RUN_KEY:
        expected = key.get(col, frame[col].iloc[0])
        values = frame[col]
        if col == "seed":
            wrong = pd.to_numeric(values, errors="coerce") != pd.to_numeric(
                pd.Series([expected]), errors="coerce")[0]
        else:
            wrong = values.astype(str) != str(expected)
        if wrong.any():
            return col, int(np.argmax(wrong.to_numpy()))
    return None


def check_same_run(frame: pd.DataFrame, key: Mapping[str, Any], where: str) -> None:
    """Every row of ``frame`` belongs to the run ``key`` (a run folder holds one run)."""
    found = _other_run(frame, key)
    if found:
        col, position = found
        raise ValueError(f"{where} has {col}={_cell(frame[col].iloc[position])!r}, but this run is "
                         f"{_describe_run(key)}")


def is_complete(run_dir: str | os.PathLike) -> bool:
    """True when ``run.json`` exists and is a JSON object (it is written atomically, last)."""
    try:
        with open(Path(run_dir) / RUN_FILE, encoding="utf-8") as handle:
            return isinstance(json.load(handle), dict)
    except (OSError, ValueError):
        return False


def file_error(path: Path, what: str) -> ResultsFileError:
    """The one-line error about ``path`` (line breaks inside names or values escaped)."""
    message = f"{path} {what}"
    return ResultsFileError(message.replace("\r", "\\r").replace("\n", "\\n"))


def _text_of(path: Path, expected: str) -> str:
    """The UTF-8 text of ``path``; a ResultsFileError when it is empty or not text."""
    data = path.read_bytes()
    if not data:
        raise file_error(path, f"is empty (0 bytes); expected {expected}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise file_error(path, f"is not UTF-8 text (byte {err.start}); expected "
                               f"{expected}") from None


def _record_lines(path: Path, text: str) -> list[int]:
    """The file line of each data row; a ResultsFileError at the first row whose number of
    fields is not the header's (a file cut off mid-row, or a stray line), or when the last
    row does not end with a newline (every writer here ends each row with one)."""
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
        lines = []
        for row in reader:
            if len(row) != len(header):
                got = ("is empty" if not row else f"has {len(row)} fields" +
                       (" (cut off?)" if len(row) < len(header) else ""))
                raise file_error(path, f"line {reader.line_num} {got}; expected the header's "
                                       f"{len(header)} comma-separated fields")
            lines.append(reader.line_num)
    except csv.Error as err:
        raise file_error(path, f"line {reader.line_num} is not CSV ({err}); expected rows of "
                               "comma-separated fields") from None
    if not text.endswith("\n"):
        raise file_error(path, f"line {text.count(chr(10)) + 1} does not end with a newline (cut "
                               "off?); expected whole rows, each ending with one")
    return lines


def _not_numbers(column: pd.Series) -> pd.Series:
    """Mask of the cells of ``column`` that hold something other than a number (``True`` and
    ``False`` count as numbers; empty cells pass)."""
    if pd.api.types.is_numeric_dtype(column) or pd.api.types.is_bool_dtype(column):
        return pd.Series(False, index=column.index)
    words = column.astype(str).str.strip().str.lower().isin(("true", "false"))
    numbers = pd.to_numeric(column.where(~words), errors="coerce")
    return column.notna() & ~words & numbers.isna()


def read_results_csv(path: str | os.PathLike, schema: CsvSchema,
                     run: Mapping[str, Any] | None = None, source: str = "") -> pd.DataFrame:
    """Read one CSV file of a run with pandas and check it against ``schema``.

    Args:
        run: the :data:`RUN_KEY` values (all or some) of the run the rows must belong to, for
            a ``one_run`` schema (the rows must agree among themselves in any case).
        source: where ``run`` comes from, for the message (e.g. the folder's config.json).

    Returns:
        What ``pd.read_csv(path)`` returns; with the schema's columns and no rows when the
        file does not exist (nothing was written yet).

    Raises:
        ResultsFileError: one line naming the file and the line or column: an empty file, a
            row with more or fewer fields than the header (a cut-off file), a missing column, a
            value that is not a number in a numeric column, an empty cell in a filled column,
            or a row of another run.
    """
    path = Path(path)
    if not path.is_file():
        return pd.DataFrame(columns=list(schema.required))
    columns = ", ".join(schema.required) + (
        " and a w_<objective>, return_<objective> pair per objective" if schema.per_objective
        else "")
    text = _text_of(path, f"a CSV header with the columns {columns}")
    lines = _record_lines(path, text)
    try:
        frame = pd.read_csv(io.StringIO(text))
    except (pd.errors.ParserError, ValueError) as err:
        raise file_error(path, f"cannot be read as CSV: {' '.join(str(err).split())}") from None
    missing = [c for c in schema.required if c not in frame.columns]
    if missing:
        raise file_error(path, f"lacks the column(s) {', '.join(missing)}; expected the columns "
                               f"{columns} (its header: "
                               f"{', '.join(map(str, frame.columns))})")
    numeric = list(schema.numeric)
    if schema.per_objective:
        try:
            weights, returns = weight_and_return_columns(frame)
        except ValueError:
            raise file_error(path, "lacks its objective columns: expected one w_<objective> and "
                                   "one return_<objective> column per objective, in the same "
                                   "order (its header: "
                                   f"{', '.join(map(str, frame.columns))})") from None
        numeric += [*weights, *returns]
    for col in numeric:
        bad = _not_numbers(frame[col]).to_numpy()
        if bad.any():
            row = int(np.argmax(bad))
            raise file_error(path, f"line {lines[row]}: column {col!r} holds "
                                   f"{_cell(frame[col].iloc[row])!r}; expected a number")
    for col in schema.filled:
        empty = frame[col].isna().to_numpy()
        if empty.any():
            raise file_error(path, f"line {lines[int(np.argmax(empty))]}: column {col!r} is empty; "
                                   "expected a value in every row")
    if schema.one_run:
        key = dict(run or {})
        found = _other_run(frame, key)
        if found:
            col, row = found
            expected = (f"this run is {_describe_run(key)}{f' ({source})' if source else ''}"
                        if col in key else
                        f"line {lines[0]} has {col}={_cell(frame[col].iloc[0])!r} (a run's file "
                        "holds one run)")
            raise file_error(path, f"line {lines[row]}: {col}={_cell(frame[col].iloc[row])!r}, but "
                                   f"{expected}: are another run's rows in this file?")
    return frame


def read_results_json(path: str | os.PathLike) -> dict[str, Any]:
    """A JSON object written by this module (``config.json``, ``run.json``).

    Raises:
        FileNotFoundError: no such file.
        ResultsFileError: an empty file, invalid JSON or not an object (one line).
    """
    path = Path(path)
    text = _text_of(path, "a JSON object")
    try:
        document = json.loads(text)
    except json.JSONDecodeError as err:
        raise file_error(path, f"is not valid JSON (line {err.lineno} column {err.colno}: "
                               f"{err.msg}); expected a JSON object") from None
    if not isinstance(document, dict):
        raise file_error(path, f"holds a JSON {type(document).__name__}; expected a JSON object")
    return document


def read_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The whole ``config.json`` document of a run folder (the configuration is its
    ``"config"``, next to ``provenance`` and ``started_at``).

    Raises:
        FileNotFoundError: when ``config.json`` is missing (not a run folder).
        ResultsFileError: it is not a JSON object with a ``"config"`` object.
    """
    run_dir = Path(run_dir)
    config_path = run_dir / CONFIG_FILE
    if not config_path.is_file():
        raise FileNotFoundError(f"{config_path} not found: {run_dir} is not a run folder")
    document = read_results_json(config_path)
    if not isinstance(document.get("config"), dict):
        raise file_error(config_path, 'has no "config" object; expected {"config": {...}, '
                                      '"provenance": {...}, ...} as training writes it')
    return document
