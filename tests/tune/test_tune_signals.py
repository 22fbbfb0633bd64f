"""Where a Ctrl-C or SIGTERM lands while a tuning runs (``tuner._signals_outside_fork_hooks``):
inside a call to the storage it is sent again once the call is done, so SQLAlchemy never
unwinds a query half-way (raised there, it invalidated the connection and then logged its
failed cursor close, a traceback on stderr: a ``quadmpc tune`` stopped by SIGTERM under load)."""

import logging
import os
import signal
import threading
import time

import pytest

sqlalchemy = pytest.importorskip("sqlalchemy")

from quadmpc.errors import Terminated  # noqa: E402
from quadmpc.sim.studies import tuner  # noqa: E402


def _raise_terminated(signum, frame):  # the quadmpc command's SIGTERM handler
    raise Terminated(signum)


def _slow_engine():
    engine = sqlalchemy.create_engine("sqlite://")

    @sqlalchemy.event.listens_for(engine, "connect")
    def _connect(dbapi_conn, _record):
        dbapi_conn.create_function("slow", 0, lambda: time.sleep(0.4) or 7)

    return engine


def test_a_sigterm_inside_a_storage_call_waits_for_its_end(caplog):
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    engine = _slow_engine()
    got, raised_after = [], []
    try:
        with caplog.at_level(logging.ERROR), tuner._signals_outside_fork_hooks():
            with pytest.raises(Terminated):
                threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGTERM)).start()
                with engine.connect() as c:
                    got.append(c.execute(sqlalchemy.text("select slow()")).scalar())
                raised_after.append(True)
                time.sleep(2.0)  # the signal, sent again, lands here
    finally:
        signal.signal(signal.SIGTERM, old)
    assert got == [7]  # the query finished: the signal did not land inside it
    assert raised_after == [True]
    assert not [r for r in caplog.records if r.name.startswith("sqlalchemy")]


def test_without_the_guard_the_signal_lands_inside_the_query():
    """The control: the same query and signal with only the command's handler raise inside
    the storage call, which never returns its value (sqlite turns the raise in its function
    into an OperationalError; elsewhere SQLAlchemy unwinds with the Terminated)."""
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    engine = _slow_engine()
    got = []
    try:
        with pytest.raises((Terminated, sqlalchemy.exc.OperationalError)) as info:
            threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGTERM)).start()
            with engine.connect() as c:
                got.append(c.execute(sqlalchemy.text("select slow()")).scalar())
            time.sleep(2.0)
    finally:
        signal.signal(signal.SIGTERM, old)
    assert got == []
    frames = [f.filename for f in __import__("traceback").extract_tb(info.tb)]
    assert any("sqlalchemy" in f for f in frames)
