"""Core statements run on the database driver's own connection, for the busiest write path.

A sentence submission is four or five tiny statements (who is asking, the rate limit, the
clip, the insert) and a commit. Through a Session and SQLAlchemy's execution contexts they
cost about 0.7 ms of Python per submission, more than the database takes to run them and the
largest part of what the application adds to the stack (docs/performance.md, "Annotators
under load"). Here the same Core statements are compiled once per dialect and handed straight
to the DBAPI cursor, with the column types' own bind and result conversions, so what is stored
and read back is exactly what SQLAlchemy would store and read.

Deliberately small: only statements whose binds are all named (``bindparam``) or literal, no
expanding IN lists, no Python-side column defaults left to fill in. :func:`compile_for` refuses
anything else instead of running it differently from SQLAlchemy.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from sqlalchemy.engine import Dialect, Engine
from sqlalchemy.sql.compiler import SQLCompiler
from sqlalchemy.sql.expression import ClauseElement
from sqlalchemy.types import TypeEngine

Processor = Callable[[Any], Any] | None


@dataclass
class CompiledStatement:
    """One statement as the driver takes it: its SQL, its binds in the driver's order with
    their conversions, and the conversion of each returned column."""

    sql: str
    positional: bool
    binds: tuple[tuple[str, Any, Processor], ...]  # name, literal value (or None), conversion
    dialect: Dialect
    column_types: tuple[TypeEngine[Any], ...]
    # From the first result's cursor.description, as SQLAlchemy does: some conversions depend
    # on the type the database reports (PostgreSQL's numeric types).
    results: tuple[Processor, ...] | None = None

    def parameters(self, values: Mapping[str, Any]) -> Sequence[Any] | dict[str, Any]:
        converted = []
        for name, literal, process in self.binds:
            value = values[name] if name in values else literal
            converted.append(process(value) if process is not None else value)
        if self.positional:
            return converted
        return {name: value for (name, _, _), value in zip(self.binds, converted, strict=True)}

    def row(self, raw: Sequence[Any], description: Sequence[Sequence[Any]]) -> tuple[Any, ...]:
        results = self.results
        if results is None:
            results = self.results = tuple(
                type_.dialect_impl(self.dialect).result_processor(self.dialect, column[1])
                for type_, column in zip(self.column_types, description, strict=True)
            )
        if not any(results):
            return tuple(raw)
        return tuple(
            process(value) if process is not None else value
            for process, value in zip(results, raw, strict=True)
        )


# Each entry keeps its statement alive, so its id is never reused for another statement.
_COMPILED: dict[tuple[int, str, str], tuple[ClauseElement, CompiledStatement]] = {}
_COMPILED_LOCK = threading.Lock()


def compile_for(statement: ClauseElement, dialect: Dialect) -> CompiledStatement:
    """``statement`` compiled for ``dialect``, once per process. Keyed by identity and kept
    for good: pass statements built once (module constants, or built by a cached function),
    never one built per call."""
    key = (id(statement), dialect.name, str(dialect.driver))
    entry = _COMPILED.get(key)
    if entry is not None:
        return entry[1]
    compiled = statement.compile(dialect=dialect)
    if not isinstance(compiled, SQLCompiler):
        raise ValueError(f"not a SQL statement: {statement!r}")
    if compiled.escaped_bind_names:
        raise ValueError(f"binds needing escapes are not supported: {compiled.escaped_bind_names}")
    # Columns whose Python-side default or onupdate SQLAlchemy would compute at execution:
    # here they would silently be stored as NULL (or not updated), so they must be given.
    prefetch = [*compiled.insert_prefetch, *compiled.update_prefetch]
    if prefetch:
        unset = ", ".join(f"{column.table.name}.{column.name}" for column in prefetch)
        raise ValueError(f"{unset}: a Python-side default or onupdate; give a value")
    positional = bool(compiled.positional)
    # As the SQL names them (compiled.binds also holds anonymous binds under interim keys).
    if positional:
        names = list(compiled.positiontup or [])
    else:
        names = list(dict.fromkeys(compiled.bind_names.values()))
    binds = []
    for name in names:
        bind = compiled.binds[name]
        if bind.expanding or bind.callable is not None:
            raise ValueError(f"bind {name!r}: expanding or callable binds are not supported")
        process = bind.type.dialect_impl(dialect).bind_processor(dialect)
        binds.append((name, bind.value, process))
    columns = getattr(statement, "exported_columns", ())
    found = CompiledStatement(
        sql=compiled.string,
        positional=positional,
        binds=tuple(binds),
        dialect=dialect,
        column_types=tuple(column.type for column in columns),
    )
    with _COMPILED_LOCK:
        _COMPILED[key] = (statement, found)
    return found


class DriverConnection:
    """A pooled DBAPI connection (from the engine's own pool: its connect events, pre-ping and
    reset-on-return apply) that runs :func:`compile_for` statements. The driver begins a
    transaction at the first statement, as it does under SQLAlchemy; nothing is committed
    until :meth:`commit`."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.dialect = engine.dialect
        self._raw = engine.raw_connection()

    def _execute(self, statement: ClauseElement, values: Mapping[str, Any]) -> Any:
        compiled = compile_for(statement, self.dialect)
        cursor = self._raw.cursor()
        cursor.execute(compiled.sql, compiled.parameters(values))
        return compiled, cursor

    def run(self, statement: ClauseElement, values: Mapping[str, Any]) -> int:
        """Execute; the number of rows it changed."""
        _, cursor = self._execute(statement, values)
        count = int(cursor.rowcount)
        cursor.close()
        return count

    def first(self, statement: ClauseElement, values: Mapping[str, Any]) -> tuple[Any, ...] | None:
        """Execute; the first row it returns (converted as SQLAlchemy would), or None."""
        compiled, cursor = self._execute(statement, values)
        raw = cursor.fetchone()
        row = None if raw is None else compiled.row(raw, cursor.description)
        cursor.close()
        return row

    def one(self, statement: ClauseElement, values: Mapping[str, Any]) -> tuple[Any, ...]:
        row = self.first(statement, values)
        if row is None:
            raise LookupError("the statement returned no row")
        return row

    def scalar(self, statement: ClauseElement, values: Mapping[str, Any]) -> Any:
        """Execute; the first column of the first row, or None."""
        row = self.first(statement, values)
        return None if row is None else row[0]

    def commit(self) -> None:
        self._raw.commit()

    def rollback(self) -> None:
        self._raw.rollback()

    def close(self) -> None:
        self._raw.close()  # back to the pool, which rolls back whatever is left


@contextmanager
def driver_connection(engine: Engine) -> Iterator[DriverConnection]:
    """A :class:`DriverConnection` for one unit of work: rolled back on error, always returned
    to the pool. The caller commits."""
    connection = DriverConnection(engine)
    try:
        yield connection
    except BaseException:
        connection.rollback()
        raise
    finally:
        connection.close()
