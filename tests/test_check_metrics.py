"""`reconbench check-metrics` runs the analytic cases against other people's metric code."""
from pathlib import Path

import pytest

from bench.cli import main

EXAMPLES = str(Path(__file__).with_name("metric_examples.py"))


def run(capsys, *argv):
    code = main(["check-metrics", *argv])
    out = capsys.readouterr()
    return code, out.out + out.err


def rows(output, result):
    """(case, metric) of every table row with this result."""
    found = []
    for line in output.splitlines():
        parts = line.split()
        verdicts = [p for p in parts[3:] if p in ("PASS", "FAIL", "SKIP")]
        if verdicts and verdicts[0] == result:
            found.append((parts[0], parts[2]))
    return found


def test_check_metrics_catches_a_precision_recall_swap_and_passes_ours(capsys):
    code, out = run(capsys, f"{EXAMPLES}:swapped_point_metrics", "--kind", "mesh")
    assert code == 1
    assert set(rows(out, "FAIL")) == {
        ("cube_missing_one_face", "prec"), ("cube_missing_one_face", "recall"),
        ("cube_with_extra_face", "prec"), ("cube_with_extra_face", "recall"),
    }
    header = out.splitlines()[0].split()
    assert header == ["case", "kind", "metric", "expected", "got", "tolerance", "result"]
    code, out = run(capsys, "metrics.mesh:point_metrics", "--kind", "mesh")
    assert code == 0 and not rows(out, "FAIL") and len(rows(out, "PASS")) > 30


def test_check_metrics_catches_the_swap_in_atlass_released_eval_mesh(capsys):
    # Atlas's keys mapped to the paper's names: only precision and recall fail, on both cubes
    code, out = run(capsys, f"{EXAMPLES}:atlas_head_eval_mesh", "--kind", "mesh", "--case", "cube",
                    "--map", "dist1=comp", "--map", "dist2=acc", "--map", "recal=recall")
    assert code == 1
    assert set(rows(out, "FAIL")) == {
        ("cube_missing_one_face", "prec"), ("cube_missing_one_face", "recall"),
        ("cube_with_extra_face", "prec"), ("cube_with_extra_face", "recall"),
    }


def test_map_renames_the_output_keys_of_a_foreign_function(capsys):
    code, out = run(capsys, f"{EXAMPLES}:atlas_named_point_metrics", "--kind", "mesh", "--case", "cube")
    assert code == 1 and ("cube_missing_one_face", "acc") in rows(out, "FAIL")  # acc is not returned
    code, out = run(capsys, f"{EXAMPLES}:atlas_named_point_metrics", "--kind", "mesh", "--case", "cube",
                    "--map", "dist1=acc", "--map", "dist2=comp", "--map", "recal=recall")
    assert code == 0
    assert ("cube_missing_one_face", "chamfer") in rows(out, "SKIP")  # optional, not returned


def test_depth_conventions_are_told_apart(capsys):
    code, out = run(capsys, f"{EXAMPLES}:atlas_depth_metrics", "--kind", "depth")
    assert code == 1
    failed = {metric for _, metric in rows(out, "FAIL")}
    assert failed == {"abs_rel", "sq_rel"}  # only the terms that divide differ
    code, _ = run(capsys, f"{EXAMPLES}:atlas_depth_metrics", "--kind", "depth", "--convention", "atlas")
    assert code == 0
    code, _ = run(capsys, "metrics.depth:depth_metrics", "--kind", "depth", "--convention", "atlas",
                  "--option", "convention=atlas")
    assert code == 0


def test_tsdf_mask_that_drops_free_space_fails(capsys):
    code, out = run(capsys, f"{EXAMPLES}:band_only_l1", "--kind", "tsdf")
    assert code == 1 and rows(out, "FAIL") == [("tsdf_free_space_counts", "l1")]
    assert len(rows(out, "SKIP")) == 2  # the alignment cases need volumes
    code, out = run(capsys, "metrics.tsdf:tsdf_l1", "--kind", "tsdf", "--inputs", "volumes")
    assert code == 0 and not rows(out, "SKIP")


def test_a_function_that_raises_is_reported_not_fatal(capsys):
    code, out = run(capsys, "numpy:array", "--kind", "mesh", "--case", "empty")
    assert code == 1 and "error" in out


@pytest.mark.parametrize("spec, message", [
    ("no_colon", "not MODULE:FUNCTION"),
    ("no_such_module_xyz:f", "cannot import"),
    ("metrics.mesh:nope", "no function 'nope'"),
    ("missing/file.py:f", "does not exist"),
])
def test_bad_function_specs_give_clear_errors(capsys, spec, message):
    code, out = run(capsys, spec, "--kind", "mesh")
    assert code == 2 and message in out
