"""The study of one tune folder, read from memory and written through to its RDB storage.

With the folder's own storage (``DIR/study.db``) the folder's lock makes the client the only
process that uses the study, so nothing in the database changes behind its back. Optuna's RDB
storage cannot know that: every ``ask`` re-reads the unfinished trials several times (the
sampler, the waiting-trial queue, each suggested parameter), and each parameter and attribute
is a transaction of several ORM queries (about 20 ms of CPU per trial, 5 to 10 times Optuna's
sampling itself).

:class:`ExclusiveStorage` is an :class:`optuna.storages.InMemoryStorage` loaded with the
study's trials, which Optuna's ``ask`` and ``tell`` use as they would any storage; it remembers
which trials changed, and :meth:`ExclusiveStorage.flush` writes them to the database in one
transaction, through Optuna's own table models (``optuna.storages._rdb.models``): the rows of a
new trial are inserted, and of a changed one the trial's row and the parameters, values and
attributes that differ from what was last written. The statements are compiled once by
SQLAlchemy from those models and run on the SQLite connection itself (``_Statement``), with
each value converted by SQLAlchemy's own bind processor of its column: through
``Connection.execute`` SQLAlchemy's work per statement was most of a flush (0.8 against 0.4 ms
of CPU per trial, alone; benchmarks/RESULTS.md). SQLite only: the folder's own storage is an
SQLite file, and a shared server is used through Optuna's RDB storage. The loop flushes after each ``ask`` (before
the trial's runs are submitted) and after each ``tell``, so the database holds every trial that
runs and every result told, as when Optuna wrote each change itself: a killed client leaves its
trials in flight RUNNING and loses nothing told. Study attributes are written at once. The
database is read back by Optuna's own RDB storage (resume, files, optuna-dashboard); a test
checks that it reads what was written, field by field.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from datetime import datetime
from typing import Any

from optuna.distributions import BaseDistribution, distribution_to_json
from optuna.storages import InMemoryStorage, RDBStorage
from optuna.storages._rdb import models
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState
from sqlalchemy import and_, bindparam, func, inspect, select

__all__ = ["ExclusiveStorage"]


class ExclusiveStorage(InMemoryStorage):
    """Study ``study_name`` of ``backend`` held in memory; changed trials go to ``backend`` on
    :meth:`flush`.

    Only for a study that no other process writes while this object is in use (the folder's
    lock guarantees it for ``DIR/study.db``); :meth:`flush` refuses to write a new trial whose
    number the database does not expect (another writer after all).
    """

    def __init__(self, backend: RDBStorage, study_name: str) -> None:
        super().__init__()
        if backend.engine.dialect.name != "sqlite":
            raise ValueError(
                f"ExclusiveStorage writes to SQLite only, not {backend.engine.dialect.name}"
            )
        self._backend = backend
        self._sql = _statements(backend.engine.dialect)
        self._backend_study = backend.get_study_id_from_name(study_name)
        self._study = super().create_new_study(
            backend.get_study_directions(self._backend_study), study_name
        )
        for key, value in backend.get_study_user_attrs(self._backend_study).items():
            super().set_study_user_attr(self._study, key, value)
        for key, value in backend.get_study_system_attrs(self._backend_study).items():
            super().set_study_system_attr(self._study, key, value)
        self._ids: dict[int, int] = {}  # trial id here -> trial id in the backend
        # each trial's rows as last written (copies: Optuna's Trial edits the FrozenTrial that
        # an InMemoryStorage hands out, and a shallow copy shares its dicts)
        self._written: dict[int, dict[str, Any]] = {}
        for t in backend.get_all_trials(self._backend_study, deepcopy=False):
            tid = super().create_new_trial(self._study, template_trial=t)
            if super().get_trial_number_from_id(tid) != t.number:
                raise RuntimeError(f"trial numbers of study '{study_name}' are not contiguous")
            self._ids[tid] = t._trial_id
            self._written[tid] = _rows(super().get_trial(tid))
        self._dirty: dict[int, None] = {}  # trials changed since the last flush, in order

    def backend_trial_id(self, trial_id: int) -> int:
        """The id in the backend of a written trial."""
        return self._ids[trial_id]

    # ------------------------------------------------------------------ study: written at once

    def create_new_study(
        self, directions: Sequence[StudyDirection], study_name: str | None = None
    ) -> int:
        raise NotImplementedError("ExclusiveStorage holds one study")

    def delete_study(self, study_id: int) -> None:
        raise NotImplementedError("ExclusiveStorage holds one study")

    def set_study_user_attr(self, study_id: int, key: str, value: Any) -> None:
        super().set_study_user_attr(study_id, key, value)
        self._backend.set_study_user_attr(self._backend_study, key, value)

    def set_study_system_attr(self, study_id: int, key: str, value: Any) -> None:
        super().set_study_system_attr(study_id, key, value)
        self._backend.set_study_system_attr(self._backend_study, key, value)

    # ------------------------------------------------------------------ trials: in memory

    def create_new_trial(self, study_id: int, template_trial: FrozenTrial | None = None) -> int:
        tid = super().create_new_trial(study_id, template_trial)
        self._dirty[tid] = None
        return tid

    def set_trial_param(
        self,
        trial_id: int,
        param_name: str,
        param_value_internal: float,
        distribution: BaseDistribution,
    ) -> None:
        super().set_trial_param(trial_id, param_name, param_value_internal, distribution)
        self._dirty[trial_id] = None

    def set_trial_state_values(
        self, trial_id: int, state: TrialState, values: Sequence[float] | None = None
    ) -> bool:
        changed = super().set_trial_state_values(trial_id, state, values)
        if changed:
            self._dirty[trial_id] = None
        return changed

    def set_trial_intermediate_value(
        self, trial_id: int, step: int, intermediate_value: float
    ) -> None:
        super().set_trial_intermediate_value(trial_id, step, intermediate_value)
        self._dirty[trial_id] = None

    def set_trial_user_attr(self, trial_id: int, key: str, value: Any) -> None:
        super().set_trial_user_attr(trial_id, key, value)
        self._dirty[trial_id] = None

    def set_trial_system_attr(self, trial_id: int, key: str, value: Any) -> None:
        super().set_trial_system_attr(trial_id, key, value)
        self._dirty[trial_id] = None

    # ------------------------------------------------------------------ the database

    def pending(self) -> int:
        """How many trials changed since the last :meth:`flush`."""
        return len(self._dirty)

    def flush(self) -> None:
        """Write the changed trials to the backend, in one transaction."""
        if not self._dirty:
            return
        ids: dict[int, int] = {}
        written: dict[int, dict[str, Any]] = {}
        gone: dict[str, list[tuple[int, Any]]] = {name: [] for name in _TABLES}
        new: dict[str, list[dict[str, Any]]] = {name: [] for name in _TABLES}
        sql = self._sql
        with self._backend.engine.begin() as conn:
            cur = conn.connection.dbapi_connection.cursor()
            for tid in self._dirty:
                t = super().get_trial(tid)
                now = written[tid] = _rows(t)
                before = self._written.get(tid)
                if before is None:
                    bid = ids[tid] = self._insert_trial(cur, t, now["trial"])
                    before = {name: {} for name in _TABLES}
                else:
                    bid = self._ids[tid]
                    if before["trial"] != now["trial"]:
                        self._update_trial(cur, t, bid, before["trial"]["state"], now["trial"])
                for name in _TABLES:
                    old, rows = before[name], now[name]
                    changed = [k for k, row in rows.items() if old.get(k) != row]
                    gone[name] += [(bid, k) for k in old if k not in rows or k in changed]
                    new[name] += [{"trial_id": bid, **rows[k]} for k in changed]
            for name in _TABLES:
                if gone[name]:
                    rows = [{"b_trial_id": b, "b_key": k} for b, k in gone[name]]
                    sql[f"delete {name}"].run(cur, rows)
                if new[name]:
                    sql[f"insert {name}"].run(cur, new[name])
        self._ids |= ids
        self._written |= written
        self._dirty = {}

    def _update_trial(
        self, cur: Any, t: FrozenTrial, bid: int, was: TrialState, columns: dict[str, Any]
    ) -> None:
        # Only from the state last written: a trial changed behind this storage's back (say,
        # failed from optuna-dashboard) is refused, as Optuna refuses to update a finished one.
        self._sql["update"].run(cur, [{"b_trial_id": bid, "b_state": was, **columns}])
        if cur.rowcount != 1:
            raise RuntimeError(
                f"trial {t.number} was changed in the database by another process (it is no "
                f"longer {was.name} there)"
            )

    def _insert_trial(self, cur: Any, t: FrozenTrial, columns: dict[str, Any]) -> int:
        self._sql["count"].run(cur, [{"b_study_id": self._backend_study}])
        (stored,) = cur.fetchone()
        if stored != t.number:
            raise RuntimeError(
                f"trial {t.number} would be stored as number {stored}: another process "
                "writes to this study"
            )
        values = {"number": t.number, "study_id": self._backend_study, **columns}
        self._sql["insert trial"].run(cur, [values])
        return int(cur.lastrowid)


class _Statement:
    """One of the flush's statements as the DB-API driver runs it: SQL compiled once by
    SQLAlchemy for the backend's dialect with named parameters, and for each parameter the
    conversion SQLAlchemy applies to its column's values (its bind processor: a trial state
    to its name, a datetime to SQLite's text). Through ``Connection.execute`` each statement
    cost some 0.1 ms of SQLAlchemy's own work, most of a flush (benchmarks/RESULTS.md)."""

    def __init__(
        self,
        stmt: Any,
        table: Any,
        dialect: Any,
        columns: list[str] | None = None,
        key: Any = None,
    ) -> None:
        named = type(dialect)(paramstyle="named")
        compiled = stmt.compile(dialect=named, column_keys=columns)
        self.sql = str(compiled)
        self.convert: dict[str, Any] = {}
        for name in compiled.binds:
            # b_<column> compares with a column; b_key with the child table's key column
            column = key if name == "b_key" else table.c[name.removeprefix("b_")]
            process = column.type.dialect_impl(dialect).bind_processor(dialect)
            if process is not None:
                self.convert[name] = process

    def run(self, cur: Any, rows: list[dict[str, Any]]) -> None:
        conv = self.convert
        if conv:
            rows = [{k: conv[k](v) if k in conv else v for k, v in row.items()} for row in rows]
        if len(rows) == 1:
            cur.execute(self.sql, rows[0])
        else:
            cur.executemany(self.sql, rows)


# The tables of Optuna's RDB schema (the storage checks the database's schema version when it
# opens it; tests/test_tune_storage.py checks that Optuna reads back what is written here).
_TRIALS = models.TrialModel.__table__
_TABLES = {  # a trial's child rows: table and the column that tells a trial's rows apart
    name: (model.__table__, model.__table__.c[key])
    for name, model, key in (
        ("params", models.TrialParamModel, "param_name"),
        ("values", models.TrialValueModel, "objective"),
        ("steps", models.TrialIntermediateValueModel, "step"),
        ("user", models.TrialUserAttributeModel, "key"),
        ("system", models.TrialSystemAttributeModel, "key"),
    )
}


def _statements(dialect: Any) -> dict[str, _Statement]:
    """The flush's statements for ``dialect`` (compiled once per storage)."""
    out = {
        "count": _Statement(
            select(func.count(_TRIALS.c.trial_id)).where(
                _TRIALS.c.study_id == bindparam("b_study_id")
            ),
            _TRIALS,
            dialect,
        ),
        "update": _Statement(
            _TRIALS.update()
            .where(
                _TRIALS.c.trial_id == bindparam("b_trial_id"),
                _TRIALS.c.state == bindparam("b_state"),
            )
            .values(
                state=bindparam("state"),
                datetime_start=bindparam("datetime_start"),
                datetime_complete=bindparam("datetime_complete"),
            ),
            _TRIALS,
            dialect,
        ),
        "insert trial": _Statement(
            _TRIALS.insert(),
            _TRIALS,
            dialect,
            ["number", "study_id", "state", "datetime_start", "datetime_complete"],
        ),
    }
    for name, (table, key) in _TABLES.items():
        out[f"delete {name}"] = _Statement(
            table.delete().where(
                and_(table.c.trial_id == bindparam("b_trial_id"), key == bindparam("b_key"))
            ),
            table,
            dialect,
            key=key,
        )
        columns = [c.name for c in table.columns if not c.primary_key]
        out[f"insert {name}"] = _Statement(table.insert(), table, dialect, columns)
    return out


# The trial model's attributes behind its time columns: Optuna's model converts a FrozenTrial's
# local time to what it stores (naive UTC since Optuna 5) through its own properties.
_TIME_KEYS = {
    col: inspect(models.TrialModel).get_property_by_column(_TRIALS.c[col]).key
    for col in ("datetime_start", "datetime_complete")
}


def _stored_times(t: FrozenTrial) -> dict[str, datetime | None]:
    """A trial's times as the RDB storage stores them (Optuna's model does the conversion)."""
    row = models.TrialModel()
    row.datetime_start = t.datetime_start
    row.datetime_complete = t.datetime_complete
    return {col: getattr(row, key) for col, key in _TIME_KEYS.items()}


def _rows(t: FrozenTrial) -> dict[str, Any]:
    """Trial ``t`` as the rows of the RDB schema: the trial's columns, and per child table
    the column values (without ``trial_id``) by key."""
    stored_value = models.TrialValueModel.value_to_stored_repr
    stored_step = models.TrialIntermediateValueModel.intermediate_value_to_stored_repr

    def value(v: float) -> dict[str, Any]:
        stored, kind = stored_value(v)
        return {"value": stored, "value_type": kind}

    def step(v: float) -> dict[str, Any]:
        stored, kind = stored_step(v)
        return {"intermediate_value": stored, "intermediate_value_type": kind}

    return {
        "trial": {"state": t.state, **_stored_times(t)},
        "params": {
            k: {
                "param_name": k,
                "param_value": d.to_internal_repr(t.params[k]),
                "distribution_json": distribution_to_json(d),
            }
            for k, d in t.distributions.items()
        },
        "values": {i: {"objective": i, **value(v)} for i, v in enumerate(t.values or [])},
        "steps": {i: {"step": i, **step(v)} for i, v in t.intermediate_values.items()},
        "user": {k: {"key": k, "value_json": json.dumps(v)} for k, v in t.user_attrs.items()},
        "system": {k: {"key": k, "value_json": json.dumps(v)} for k, v in t.system_attrs.items()},
    }
