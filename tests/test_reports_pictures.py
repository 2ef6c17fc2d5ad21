"""Pictures a reader judges at a glance: error-coloured meshes (PLY), the same two views
for every method of a scene, depth figures, and report.html opened in a real browser."""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest
import trimesh
from PIL import Image

from store.codec import write_json
from store.files import write_depth_png, write_mesh
from store.results import SceneResult
from reports.page import write_report
from reports.pictures import CLIP_FACTOR, error_colors, fscore_threshold

THRESHOLD = 0.05  # the run's F-score threshold, as stored in each row's cache key
ROOM = (3.0, 3.0, 2.5)  # x, y, z extents (metres); z is up, the floor at z = 0


def room(drop_ceiling=False, lift=0.0) -> trimesh.Trimesh:
    """A closed box room, floor at z = lift; drop_ceiling removes the top two triangles."""
    box = trimesh.creation.box(extents=ROOM)
    box.apply_translation([0, 0, ROOM[2] / 2 + lift])
    box = box.subdivide().subdivide()  # vertices inside each face: a colour per place
    if drop_ceiling:
        keep = box.triangles_center[:, 2] < lift + ROOM[2] - 1e-6
        box = trimesh.Trimesh(box.vertices, box.faces[keep], process=False)
    return box


def camera(hw=(60, 80)) -> dict:
    """A GT camera at the room's centre, 1.2 m high, looking along +x (OpenCV axes)."""
    c2w = np.eye(4)
    c2w[:3, 0] = [0, -1, 0]  # x right
    c2w[:3, 1] = [0, 0, -1]  # y down
    c2w[:3, 2] = [1, 0, 0]  # z forward
    c2w[:3, 3] = [0, 0, 1.2]
    h, w = hw
    return {"frame_id": "0", "K": [[40.0, 0, (w - 1) / 2], [0, 40.0, (h - 1) / 2], [0, 0, 1]],
            "cam_to_world": c2w.tolist(), "hw": list(hw)}


def results(out, external=()):
    """A results folder of one scene: the GT room, 'good' (the room without its ceiling,
    1 cm high) and 'floater' (the room plus a plate 50 cm above the floor), each with a
    depth map, and the scene's preview; methods named in `external` have rows as
    `reconbench score` writes them."""
    cam = camera()
    gt_depth = np.full(cam["hw"], 1.5, np.float32)
    prev = out / "previews" / "tiny" / "s0"
    write_mesh(prev / "gt_mesh.ply", room())
    write_depth_png(prev / "gt_depth" / "0.png", gt_depth)
    write_json(prev / "cameras.json", {"dataset": "tiny", "scene": "s0", "frames": [cam]})
    plate = trimesh.creation.box(extents=(1.0, 1.0, 0.02))
    plate.apply_translation([0, 0, 0.5])
    meshes = {"good": room(drop_ceiling=True, lift=0.01), "floater": trimesh.util.concatenate([room(), plate])}
    for i, (name, mesh) in enumerate(meshes.items()):
        res = SceneResult(out, name, "s0")
        write_mesh(res.dir / "mesh.ply", mesh)
        write_depth_png(res.dir / "depth" / "0.png", gt_depth + 0.1 * i)
        row = dict(dataset="tiny", scene="s0", method=name, label=name, protocol="atlas", convention="supplement",
                   status="ok", error="", fscore=0.9 - 0.3 * i, own_abs_rel=0.01 + 0.05 * i, prec=0.9, recall=0.9,
                   depth_from="own", seconds=1.0, peak_mb=10.0)
        if name in external:
            row.update(label=f"{name} (external)", external=True, seconds=float("nan"), peak_mb=float("nan"))
        res.save_row(row, {"config_hash": "x", "eval": {"threshold": THRESHOLD}})
    return meshes


def _ply_colors(path):
    m = trimesh.load(path, process=False)
    return m, np.asarray(m.visual.vertex_colors)[:, :3].astype(int)


def test_accuracy_colours_the_mesh_by_distance_to_gt_and_completeness_the_gt_by_distance_to_it(tmp_path):
    results(tmp_path)
    report = write_report(tmp_path)
    zero, full = error_colors(np.array([0.0]), 1)[0, :3], error_colors(np.array([1.0]), 1)[0, :3]
    half = error_colors(np.array([0.5]), 1)[0, :3]
    # 'good' sits 1 cm above the GT: its floor is 1 cm off, a tenth of the 0-10 cm map; its walls lie on the GT's
    m, c = _ply_colors(tmp_path / "plots" / "s0" / "good.accuracy.ply")
    dist = m.metadata["_ply_raw"]["vertex"]["data"]["distance"]
    floor = (m.vertices[:, 2] < 0.02) & (np.abs(m.vertices[:, :2]).max(axis=1) < 1.4)  # off the walls
    walls = (m.vertices[:, 2] > 0.02) & (m.vertices[:, 2] < 2.4)
    assert np.allclose(dist[floor], 0.01, atol=1e-4) and np.allclose(dist[walls], 0, atol=1e-4)
    assert (c[floor] == error_colors(np.array([0.01]), CLIP_FACTOR * THRESHOLD)[0, :3]).all()
    # its completeness: the GT ceiling it lacks is 2.49 m away: saturated; the floor 1 cm: cool
    gt, c = _ply_colors(tmp_path / "plots" / "s0" / "good.completeness.ply")
    top = gt.vertices[:, 2] > ROOM[2] - 1e-6
    inner_top = top & (np.abs(gt.vertices[:, :2]).max(axis=1) < 1.0)
    assert (c[inner_top] == full).all()
    assert (np.abs(c[gt.vertices[:, 2] < 1e-6] - zero).sum(axis=1) < np.abs(half - zero).sum()).all()
    # 'floater': the plate's vertices are 0.5 m off (saturated), the room's are exact
    m, c = _ply_colors(tmp_path / "plots" / "s0" / "floater.accuracy.ply")
    plate = np.abs(m.vertices[:, 2] - 0.5) < 0.02
    assert plate.sum() == 8 and (c[plate] == full).all() and (c[~plate] == zero).all()
    # the report links every mesh and coloured PLY
    md = (tmp_path / "report.md").read_text()
    for link in ("good/s0/mesh.ply", "plots/s0/good.accuracy.ply", "plots/s0/floater.completeness.ply"):
        assert f"]({link})" in md
    assert set(report["scenes"]["s0"]["meshes"]) == {"good", "floater"}


def test_the_threshold_comes_from_the_stored_evaluation_settings(tmp_path):
    results(tmp_path)
    row = {"result_dir": str(tmp_path / "good" / "s0"), "protocol": "atlas"}
    assert fscore_threshold(row) == THRESHOLD
    from metrics.mesh import make_protocol

    row["result_dir"] = str(tmp_path / "nowhere")
    assert fscore_threshold(row) == make_protocol("atlas").threshold


def test_one_figure_per_view_has_every_method_at_legible_size(tmp_path):
    results(tmp_path)
    figures = dict((p.name, p) for _, p in write_report(tmp_path)["figures"])
    for name in ("top.png", "camera.png", "depth.png"):
        assert figures[name].parent == tmp_path / "plots" / "s0"
    for name in ("top.png", "camera.png"):
        w, h = Image.open(figures[name]).size
        assert w >= 2 * 480 and h >= 2 * 300  # two methods x (accuracy, completeness), each >= 480 px wide


def test_the_top_view_cuts_the_ceiling_away_and_shows_the_floor(tmp_path):
    from reports.pictures import colored_mesh
    from reports.render import render_pictures, top_view

    gt = room()
    d = np.where(gt.vertices[:, 2] > 2.0, 1.0, 0.05)  # on 0-10 cm: the ceiling dark red, the rest green
    cmesh = colored_mesh(gt, d, 0.1)
    view = top_view(gt.bounds[0], [*gt.bounds[1][:2], 2.0], (2, 1.0))  # the box up to the cut
    (seen,), _ = render_pictures([cmesh], view)
    keep = cmesh.triangles_center[:, 2] < 2.0
    cut = trimesh.Trimesh(cmesh.vertices, cmesh.faces[keep], vertex_colors=cmesh.visual.vertex_colors, process=False)
    (img,), _ = render_pictures([cut], view)
    h, w, _ = img.shape
    centre = img[h // 2 - 5: h // 2 + 5, w // 2 - 5: w // 2 + 5].reshape(-1, 3).astype(int)
    assert seen[h // 2, w // 2, 0] > seen[h // 2, w // 2, 1] + 50  # the ceiling, red, covers the room
    assert (centre[:, 1] > centre[:, 0] + 30).all()  # cut away: the green floor
    # every wall's inner face shows around the floor (a perspective view from above)
    for band in (img[h // 2, 30:100], img[h // 2, -100:-30], img[30:100, w // 2], img[-100:-30, w // 2]):
        assert (band.astype(int)[:, 1] > band[:, 0] + 30).all()


def test_no_pictures_draws_the_charts_only(tmp_path):
    from bench.cli import main

    results(tmp_path)
    assert main(["report", str(tmp_path), "--no-pictures"]) == 0
    assert not (tmp_path / "plots" / "s0").exists()
    assert (tmp_path / "plots" / "fscore_absrel.png").exists()
    assert "pictures turned off" in (tmp_path / "report.md").read_text()


# ------------------------------------------------------------------ the page in a real browser
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--virtual-time-budget=10000"]

# appended to a copy of the page: after load, what a reader would see, as JSON in #check
CHECK_JS = """<script>
window.addEventListener("load", function () {
  var imgs = Array.from(document.images), t = document.querySelector("table"), ths = t.querySelectorAll("th");
  var col = Array.from(ths).findIndex(function (th) { return th.textContent.trim() === "F-score"; });
  ths[col].click();
  var sorted = Array.from(t.tBodies[0].rows).map(function (r) { return parseFloat(r.cells[col].textContent); });
  var text = document.body.innerText;
  var out = {images: imgs.length, broken: imgs.filter(function (i) { return !i.complete || i.naturalWidth === 0; })
               .map(function (i) { return i.getAttribute("src"); }),
             tables: document.querySelectorAll("table").length, sorted: sorted,
             labels: Array.from(t.tBodies[0].rows).map(function (r) { return r.cells[0].textContent.trim(); }),
             raw: ["|---", "![", "**", "]("].filter(function (s) { return text.indexOf(s) >= 0; }),
             links: Array.from(document.querySelectorAll("a")).map(function (a) { return a.getAttribute("href"); })};
  var pre = document.createElement("pre"); pre.id = "check"; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def _chromium(args, tmp_path):
    profile = tmp_path / f"profile-{len(os.listdir(tmp_path))}"
    proc = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True,
                          timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install chromium)")
def test_report_html_opens_in_chromium_with_its_tables_and_every_image(tmp_path):
    out = tmp_path / "results"
    results(out, external={"floater"})
    write_report(out)
    page = out / "report.html"
    check = out / "check.html"  # beside the page: the same relative image paths
    check.write_text(page.read_text().replace("</body>", CHECK_JS + "</body>"))
    dom = _chromium(["--dump-dom", check.as_uri()], tmp_path)
    got = json.loads(dom.split('<pre id="check">')[1].split("</pre>")[0].replace("&quot;", '"'))
    assert got["images"] >= 6 and got["broken"] == []  # charts, depth, top and camera figures
    assert got["tables"] >= 3 and got["raw"] == []
    assert got["sorted"] == sorted(got["sorted"])  # a click on F-score sorted the leaderboard
    assert sorted(got["labels"]) == ["floater (external)", "good"]  # an outside result beside a built-in one
    assert "plots/s0/good.accuracy.ply" in got["links"] and "good/s0/mesh.ply" in got["links"]
    shot = tmp_path / "report.png"
    _chromium(["--window-size=1280,2400", f"--screenshot={shot}", page.as_uri()], tmp_path)
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (2400, 1280) and img.std() > 10  # a page drawn, not a blank one


def test_a_second_report_keeps_the_pictures_until_a_row_changes(tmp_path):
    results(tmp_path)
    first = write_report(tmp_path)
    top = tmp_path / "plots" / "s0" / "top.png"
    drawn = top.stat().st_mtime_ns
    again = write_report(tmp_path)
    assert again["scenes"]["s0"].get("cached") and top.stat().st_mtime_ns == drawn
    assert [p for _, p in again["figures"]] == [p for _, p in first["figures"]]
    assert again["scenes"]["s0"]["meshes"] == first["scenes"]["s0"]["meshes"]
    f = tmp_path / "good" / "s0" / "metrics.json"
    f.write_text(f.read_text().replace('"fscore": 0.9', '"fscore": 0.8'))  # a rerun of one method
    third = write_report(tmp_path)
    assert not third["scenes"]["s0"].get("cached") and top.stat().st_mtime_ns != drawn
