"""The results store's row type: what the runner writes reads back the same, an old or
partial row reads back with the row type's defaults, a file without a row is one line."""
import math

import pytest

from store.codec import read_json, write_json
from store.results import SceneResult, load_rows
from store.row import FAILED, OK, SceneRow, normalise


def test_a_row_reads_back_as_it_was_written(tmp_path):
    row = SceneRow(dataset="d", scene="s", method="m:v", protocol="atlas", convention="supplement",
                   seconds=1.5, peak_mb=100.0, gpu_peak_mb=0.0, columns={"fscore": 0.25, "acc": math.inf, "depth_from": "own", "own_abs_rel": 0.1})
    SceneResult(tmp_path, "m:v", "s").save_row(row, {"k": 1})
    [back] = load_rows(tmp_path)
    assert back.pop("result_dir") == str(tmp_path / "m+v" / "s")
    assert back == {**row.to_dict(), "l1_source": ""}  # the one column default a row lacks
    assert SceneRow.from_dict(back) == SceneRow(**{**vars(row), "columns": {**row.columns, "l1_source": ""}})


def test_a_partial_old_row_gets_the_row_types_defaults():
    old = {"scene": "s", "method": "m", "status": FAILED, "protocol": "culled", "depth_source": "method"}
    row = normalise(old)
    assert row["label"] == "m" and row["dataset"] == "" and row["shard"] == "1/1" and math.isnan(row["seconds"])
    assert row["depth_from"] == "own"  # the old word for the own depth
    assert row["fscore"] == 0.0 and row["status"] == FAILED  # a failed row from before the policy: empty scores
    assert normalise({"scene": "s", "method": "m", "status": None})["status"] == OK


def test_a_result_file_without_a_row_is_one_line(tmp_path):
    write_json(tmp_path / "m" / "s" / "metrics.json", {"row": {"scene": "s"}, "cache_key": {}})
    with pytest.raises(ValueError, match=r"metrics.json: no result row") as e:
        load_rows(tmp_path)
    assert "\n" not in str(e.value)
    assert read_json(tmp_path / "m" / "s" / "metrics.json")["row"] == {"scene": "s"}
