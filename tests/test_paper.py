"""The paper's tables from rows (reports/paper.py): the paper's figures beside ours,
ablation rows played by the right methods, and honest verdicts on the claims."""
import numpy as np
import pytest

from reports.html import markdown_page
from reports.paper import ABLATIONS, PAPER_MAIN, claim_verdicts, method_scores, paper_markdown

# per method: (abs_rel, rmse, l1, fscore) on scene a and on scene b
SCORES = {
    "volumefusion": [(0.05, 0.20, 0.10, 0.60), (0.06, 0.22, 0.12, 0.55)],
    "volumefusion:rot-interp": [(0.06, 0.25, 0.12, 0.50), (0.07, 0.26, 0.13, 0.50)],
    "volumefusion:conv3d": [(0.08, 0.30, 0.15, 0.40), (0.05, 0.30, 0.15, 0.45)],  # better AbsRel on b only
    "volumefusion:no-mask": [(0.04, 0.19, 0.11, 0.58), (0.05, 0.21, 0.11, 0.57)],  # better than the full model
    "atlas": [(0.07, 0.28, 0.14, 0.45), (0.08, 0.29, 0.16, 0.44)],
}


def _rows():
    rows = []
    for method, per_scene in SCORES.items():
        for scene, (ar, rmse, l1, f) in zip(("a", "b"), per_scene):
            r = {"dataset": "synthetic", "scene": scene, "method": method, "label": method, "status": "ok",
                 "protocol": "atlas", "convention": "supplement", "depth_from": "mesh",
                 "mesh_abs_rel": ar, "mesh_abs_diff": ar * 2, "mesh_sq_rel": ar / 2, "mesh_rmse": rmse,
                 "l1": l1, "fscore": f, "acc": 0.05, "comp": 0.1}
            if method == "volumefusion":  # stage-1 depth before fusion: worse than after
                r.update(own_abs_rel=ar * 2, own_abs_diff=ar * 4, own_sq_rel=ar, own_rmse=rmse * 2)
            rows.append(r)
    return rows


def _verdicts():
    return {v["claim"].text: v for v in claim_verdicts(method_scores(_rows()))}


def test_claims_are_judged_on_the_means_and_counted_per_scene():
    v = _verdicts()
    assert v["fused depth (after fusion) is better than stage-1 depth (before fusion)"]["status"] == "reproduced"
    assert v["PosedConv is better than Rot interp"]["status"] == "reproduced"
    assert v["two stage is better than single stage (Atlas)"]["status"] == "reproduced"
    assert v["the overlap mask helps"]["status"] == "not reproduced"  # no-mask wins on every metric
    assert v["the depth embedding helps"]["status"] == "not run"  # no-depth has no rows
    rot = {p["metric"]: p for p in v["Rot interp is better than 3D Conv"]["metrics"]}
    # AbsRel: means 0.065 (rot-interp) vs 0.065 (conv3d) -> does not hold; it holds on scene a only
    assert rot["abs_rel"]["better"] == pytest.approx(0.065) and rot["abs_rel"]["worse"] == pytest.approx(0.065)
    assert not rot["abs_rel"]["holds"] and (rot["abs_rel"]["scenes"], rot["abs_rel"]["of"]) == (1, 2)
    assert rot["fscore"]["holds"] and rot["fscore"]["scenes"] == 2
    assert v["Rot interp is better than 3D Conv"]["status"] == "partly reproduced"


def test_tables_put_ours_beside_the_papers_figures_in_grey():
    md, _ = paper_markdown(_rows(), "t")
    # Table 1: VolumeFusion's row of the paper, labelled and grey
    assert '<i style="color:grey">VolumeFusion (paper, ScanNet)</i>' in md
    assert '<i style="color:grey">.508</i>' in md and f"{PAPER_MAIN['COLMAP']['l1']:.3f}"[1:] in md
    # PosedConv ablation: our volumefusion row (AbsRel mean .055, best of the three: bold)
    posed = md.split("## PosedConv ablation")[1].split("##")[0]
    assert "| PosedConv (Disc K Rot) | `volumefusion` | **.055** | **.210** | **.110** | **.575** |" in posed
    assert "`volumefusion:no-depth` (not run)" in md
    # before vs after fusion: the stage-1 row carries the depth_* columns
    before = md.split("## Depth before and after fusion")[1].split("##")[0]
    assert "| VolumeFusion stage 1, Z~ (before fusion) | .110 |" in before
    html = markdown_page(md, "t")
    assert '<i style="color:grey">.508</i>' in html and "<table>" in html
    assert "<li>AbsRel: " in html and "|---" not in html and "**" not in html  # nested claim lists, no raw markdown


def test_every_ablation_row_names_a_registered_method_or_variant():
    from methods.volumefusion.volumefusion import VARIANTS

    names = {"volumefusion", "atlas"} | {f"volumefusion:{v}" for v in VARIANTS if v}
    assert all(r.method in names for ab in ABLATIONS for r in ab.rows)
    assert np.isfinite([r.paper[k] for ab in ABLATIONS for r in ab.rows for k in ab.columns]).all()
