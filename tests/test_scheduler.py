"""`--shard auto`: job-array variables of Slurm and Grid Engine, without a scheduler."""
import pytest

from bench.runner import parse_shard, shard_scenes
from bench.scheduler import shard_from_environment

ARRAY_VARS = ("SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT", "SLURM_ARRAY_TASK_MIN", "SLURM_ARRAY_TASK_MAX",
              "SLURM_ARRAY_TASK_STEP", "SGE_TASK_ID", "SGE_TASK_FIRST", "SGE_TASK_LAST", "SGE_TASK_STEPSIZE",
              "PBS_ARRAY_INDEX", "PBS_ARRAYID", "LSB_JOBINDEX", "AWS_BATCH_JOB_ARRAY_INDEX", "JOB_COMPLETION_INDEX")


def slurm(task, first, last, step=1):
    return {"SLURM_ARRAY_TASK_ID": str(task), "SLURM_ARRAY_TASK_MIN": str(first), "SLURM_ARRAY_TASK_MAX": str(last),
            "SLURM_ARRAY_TASK_STEP": str(step), "SLURM_ARRAY_TASK_COUNT": str((last - first) // step + 1)}


@pytest.mark.parametrize("first", [0, 1, 5])
def test_the_tasks_of_a_slurm_array_cover_every_scene_once_whatever_its_first_index(first):
    names = [f"scene{i:02d}" for i in range(10)]
    shards = [shard_from_environment(slurm(t, first, first + 3)) for t in range(first, first + 4)]
    assert shards == [(1, 4), (2, 4), (3, 4), (4, 4)]
    covered = sorted(n for s in shards for n in shard_scenes(names, s))
    assert covered == names


def test_a_slurm_array_with_a_step():
    assert [shard_from_environment(slurm(t, 0, 8, 2)) for t in (0, 2, 4, 6, 8)] == [(k, 5) for k in range(1, 6)]


def test_a_slurm_array_of_listed_indices_is_refused():
    env = {"SLURM_ARRAY_TASK_ID": "4", "SLURM_ARRAY_TASK_MIN": "1", "SLURM_ARRAY_TASK_MAX": "9",
           "SLURM_ARRAY_TASK_STEP": "1", "SLURM_ARRAY_TASK_COUNT": "3"}  # --array=1,4,9
    with pytest.raises(ValueError, match="not on an evenly spaced array.*--shard K/N"):
        shard_from_environment(env)


def test_grid_engine_tasks():
    env = {"SGE_TASK_ID": "3", "SGE_TASK_FIRST": "1", "SGE_TASK_LAST": "4", "SGE_TASK_STEPSIZE": "1"}
    assert shard_from_environment(env) == (3, 4)
    # outside an array SGE writes "undefined": not an array task
    with pytest.raises(ValueError, match="not inside a job array"):
        shard_from_environment({"SGE_TASK_ID": "undefined"})


def test_schedulers_that_do_not_say_the_array_size_get_an_error_saying_what_to_give():
    with pytest.raises(ValueError, match="PBS Pro sets PBS_ARRAY_INDEX=2 .*give --shard K/N"):
        shard_from_environment({"PBS_ARRAY_INDEX": "2"})
    with pytest.raises(ValueError, match="LSF sets LSB_JOBINDEX"):
        shard_from_environment({"LSB_JOBINDEX": "7"})


def test_parse_shard_auto_reads_the_environment(monkeypatch):
    for var in ARRAY_VARS:
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(ValueError, match="not inside a job array .*SLURM_ARRAY_TASK_ID"):
        parse_shard("auto")
    for k, v in slurm(12, 10, 13).items():
        monkeypatch.setenv(k, v)
    assert parse_shard("auto") == (3, 4)
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "x")
    with pytest.raises(ValueError, match="SLURM_ARRAY_TASK_ID='x' is not a whole number"):
        parse_shard("auto")
