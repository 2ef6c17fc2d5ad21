"""`--shard auto`: the shard K/N of this task of a cluster job array, from its environment.

Supported (they say both the task's index and the array's extent):

- Slurm: SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_COUNT, SLURM_ARRAY_TASK_MIN,
  SLURM_ARRAY_TASK_MAX, SLURM_ARRAY_TASK_STEP (`--array=0-9`, `1-100`, `0-98:2`).
- Grid Engine (SGE, Univa/Altair GE, Open Grid Scheduler): SGE_TASK_ID, SGE_TASK_FIRST,
  SGE_TASK_LAST, SGE_TASK_STEPSIZE (`qsub -t 1-10`).

Recognised but not enough on their own (they give the task's index, not the array's size
or first index), so the error says to pass `--shard K/N` from them: PBS Pro
(PBS_ARRAY_INDEX), Torque (PBS_ARRAYID), LSF (LSB_JOBINDEX), AWS Batch
(AWS_BATCH_JOB_ARRAY_INDEX), Kubernetes indexed jobs (JOB_COMPLETION_INDEX).
"""
from __future__ import annotations

import os
from typing import Mapping

AUTO = "auto"

# scheduler name -> (index, first, last, step, count) variable names (None: not set by it)
_ARRAYS = {
    "Slurm": ("SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_MIN", "SLURM_ARRAY_TASK_MAX", "SLURM_ARRAY_TASK_STEP",
              "SLURM_ARRAY_TASK_COUNT"),
    "Grid Engine": ("SGE_TASK_ID", "SGE_TASK_FIRST", "SGE_TASK_LAST", "SGE_TASK_STEPSIZE", None),
}
# index variables of schedulers that do not say the array's extent
_INDEX_ONLY = {
    "PBS Pro": "PBS_ARRAY_INDEX", "Torque": "PBS_ARRAYID", "LSF": "LSB_JOBINDEX",
    "AWS Batch": "AWS_BATCH_JOB_ARRAY_INDEX", "Kubernetes": "JOB_COMPLETION_INDEX",
}


def _int(env: Mapping[str, str], name: str | None, default: int | None = None) -> int | None:
    if name is None or env.get(name, "") in ("", "undefined"):  # SGE writes "undefined" outside arrays
        return default
    try:
        return int(env[name])
    except ValueError:
        raise ValueError(f"--shard auto: {name}={env[name]!r} is not a whole number") from None


def shard_from_environment(env: Mapping[str, str] | None = None) -> tuple[int, int]:
    """(K, N), 1-based, of the job-array task this process runs in.

    K counts the task's place in the array (first task: K = 1, whatever index the array
    starts at, and with its step); N is the number of tasks. An array whose indices are
    not evenly spaced (`--array=1,4,9`), or no array variable at all, is an error that
    says what to give instead.
    """
    env = os.environ if env is None else env
    for name, (v_id, v_first, v_last, v_step, v_count) in _ARRAYS.items():
        idx = _int(env, v_id)
        if idx is None:
            continue
        first = _int(env, v_first, 0 if name == "Slurm" else 1)
        step = _int(env, v_step, 1)
        last = _int(env, v_last)
        count = _int(env, v_count)
        if step is None or step < 1:
            raise ValueError(f"--shard auto: {name} array step {step} must be >= 1")
        if count is None:
            if last is None:
                raise ValueError(f"--shard auto: {v_id} is set but not {v_last}: cannot tell the array's size")
            count = (last - first) // step + 1
        spaced = last is None or (last - first) // step + 1 == count
        if not spaced or (idx - first) % step or not 0 <= (idx - first) // step < count:
            raise ValueError(
                f"--shard auto: {name} task {idx} is not on an evenly spaced array "
                f"({v_first}={first}, {v_last}={last}, step {step}, {count} tasks); give --shard K/N instead"
            )
        return (idx - first) // step + 1, count
    for name, var in _INDEX_ONLY.items():
        if env.get(var, "") != "":
            raise ValueError(
                f"--shard auto: {name} sets {var}={env[var]} but not the array's size or first index; "
                f"give --shard K/N (1 <= K <= N), e.g. --shard $(({var} + 1))/N for an array numbered from 0"
            )
    known = ", ".join(v[0] for v in _ARRAYS.values())
    raise ValueError(f"--shard auto: not inside a job array (none of {known} is set); give --shard K/N")
