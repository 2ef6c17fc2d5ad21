"""Native code that can crash the process, run in a child process instead.

A segfault or an abort inside a C++ library (pycolmap's Poisson meshing, say) cannot be
caught in Python: it ends the interpreter, and with it the whole benchmark run. Stages
that call such code go through `run_isolated`, which runs a function in a fresh process
(multiprocessing's spawn context: no fork of a process holding Open3D's or torch's
threads) and turns its death by a signal into a `NativeCrash` naming the stage, which
the runner records as that scene's failed row.

Inside the child, `stage("poisson_meshing")` says which native call runs now, so the
error names it: "colmap: poisson_meshing died with SIGSEGV".
"""
from __future__ import annotations

import multiprocessing
import pickle
import signal
import traceback
from typing import Any, Callable

_CONN = None  # the pipe to the parent, inside a child of run_isolated


class NativeCrash(RuntimeError):
    """A child process of run_isolated died (a signal, or an exit without a result)."""


def stage(name: str) -> None:
    """Say which native stage runs now (inside run_isolated's child; a no-op elsewhere)."""
    if _CONN is not None:
        _CONN.send(("stage", name))


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _child(conn, fn, args, kwargs) -> None:
    global _CONN
    _CONN = conn
    try:
        result = fn(*args, **kwargs)
    except BaseException as e:  # sent to the parent, which raises it there
        try:
            payload = pickle.dumps(e)
        except Exception:
            payload = None
        conn.send(("error", (payload, f"{type(e).__name__}: {e}", traceback.format_exc())))
    else:
        conn.send(("ok", result))
    finally:
        conn.close()


def run_isolated(who: str, fn: Callable[..., Any], *args, timeout: float | None = None, **kwargs) -> Any:
    """fn(*args, **kwargs) in a spawned child process; its return value (picklable).

    An exception in the child is raised here again (the same type when it pickles, else
    a RuntimeError with its text). A child killed by a signal, or one that exits without
    a result, raises NativeCrash("<who>: <stage> died with SIGSEGV"), <stage> being the
    last name the child gave `stage` (else fn's name). timeout (s): past it the child is
    killed and NativeCrash says so. fn must be importable by name (a module-level
    function), as the spawn context requires."""
    ctx = multiprocessing.get_context("spawn")
    parent_conn, child_conn = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child_conn, fn, args, kwargs), daemon=True)
    proc.start()
    child_conn.close()
    where = getattr(fn, "__name__", "child")
    outcome = None
    try:
        while True:
            if timeout is not None and not parent_conn.poll(timeout):
                proc.kill()
                proc.join()
                raise NativeCrash(f"{who}: {where} ran past {timeout:g} s and was stopped")
            try:
                kind, value = parent_conn.recv()
            except EOFError:
                break
            if kind == "stage":
                where = value
            else:
                outcome = (kind, value)
                break
    finally:
        parent_conn.close()
        proc.join()
    if outcome is None:
        code = proc.exitcode
        how = f"with {_signal_name(-code)}" if code is not None and code < 0 else f"with exit code {code}"
        raise NativeCrash(f"{who}: {where} died {how}")
    kind, value = outcome
    if kind == "ok":
        return value
    payload, text, child_traceback = value
    error = None
    if payload is not None:
        try:
            error = pickle.loads(payload)
        except Exception:
            error = None
    if isinstance(error, SystemExit):  # sys.exit in the child ends the child, not this run
        raise NativeCrash(f"{who}: {where} exited with code {error.code!r}")
    if isinstance(error, BaseException):
        raise error
    raise RuntimeError(f"{who}: {where}: {text}\n{child_traceback}")
