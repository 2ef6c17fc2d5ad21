"""Native stages in a child process: a signal is the scene's failure, never the run's."""
import os
import signal

import numpy as np
import pytest

from methods.colmap.isolate import NativeCrash, run_isolated, stage


def segfault_in_poisson(*args):
    """A stand-in for pycolmap's poisson_meshing on a 7-point cloud."""
    stage("poisson_meshing")
    os.kill(os.getpid(), signal.SIGSEGV)


def add(a, b):
    stage("adding")
    return a + b


def raise_value_error():
    raise ValueError("bad input file x.bin")


def call_sys_exit():
    raise SystemExit(3)


def test_a_child_killed_by_sigsegv_is_an_exception_naming_the_stage_and_the_signal():
    with pytest.raises(NativeCrash, match=r"^colmap: poisson_meshing died with SIGSEGV$"):
        run_isolated("colmap", segfault_in_poisson, "fused.ply")


def test_the_childs_result_and_its_exceptions_come_back():
    assert run_isolated("m", add, np.arange(3), 1).tolist() == [1, 2, 3]
    with pytest.raises(ValueError, match="bad input file x.bin"):
        run_isolated("m", raise_value_error)
    with pytest.raises(NativeCrash, match="call_sys_exit exited with code 3"):
        run_isolated("m", call_sys_exit)
