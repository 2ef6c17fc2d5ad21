"""The interactive 3D view of report.html: the compact glTF it reads, the budget of a
scene's data, and the page in a real browser (headless Chromium driven through the
DevTools protocol over a pipe: real mouse events, real WebGL)."""
import base64
import fcntl
import gzip
import io
import json
import os
import shutil
import subprocess
import time

import numpy as np
import pytest
import trimesh
from PIL import Image

from reports.glb import glb_bytes, quantize_positions, spatial_order
from reports.page import write_report
from reports.pictures import CLIP_FACTOR, error_colors
from reports.viewer import VIEW_FILE, error_levels, scene_view
from test_reports_pictures import FLAGS, THRESHOLD, camera, results, room

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _view_doc(path) -> dict:
    text = path.read_text()
    assert text.startswith("reconbenchScene(") and text.endswith(");\n")
    return json.loads(text[len("reconbenchScene("):-3])


def read_glb(data: bytes) -> dict:
    """A .glb read as the glTF 2.0 spec says (byte strides, normalized integers, the node's
    scale and translation): {'positions': N x 3 metres, 'faces': M x 3 or None, name: N values}.
    trimesh is no referee here: it ignores `normalized` on integer positions."""
    n_json = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + n_json])
    body = data[20 + n_json + 8:]
    kinds = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32}
    width = {"SCALAR": 1, "VEC3": 3}

    def accessor(i):
        a = doc["accessors"][i]
        v = doc["bufferViews"][a["bufferView"]]
        dtype, k = np.dtype(kinds[a["componentType"]]), width[a["type"]]
        stride = v.get("byteStride", dtype.itemsize * k)
        raw = np.frombuffer(body, np.uint8, a["count"] * stride, v["byteOffset"] + a.get("byteOffset", 0))
        x = raw.reshape(a["count"], stride)[:, :dtype.itemsize * k].copy().view(dtype).reshape(a["count"], k)
        return x / np.iinfo(dtype).max if a.get("normalized") else x

    node, prim = doc["nodes"][0], doc["meshes"][0]["primitives"][0]
    out = {"positions": accessor(prim["attributes"]["POSITION"]) * node["scale"] + node["translation"],
           "faces": accessor(prim["indices"]).reshape(-1, 3) if "indices" in prim else None, "doc": doc}
    out.update({k: accessor(i)[:, 0] for k, i in prim["attributes"].items() if k.startswith("_")})
    return out


def _glb(b64: str) -> dict:
    return read_glb(gzip.decompress(base64.b64decode(b64)))


# ------------------------------------------------------------------ the file
def test_glb_positions_come_back_within_a_quantization_step_and_faces_unchanged():
    mesh = room()
    levels = (np.arange(len(mesh.vertices)) % 256).astype(np.uint8)
    data = glb_bytes(mesh.vertices, mesh.faces, {"_ERROR_0": levels})
    back = read_glb(data)
    _, _, extent = quantize_positions(mesh.vertices)
    assert np.abs(back["positions"] - mesh.vertices).max() <= (extent / 65535).max()
    assert (back["faces"] == mesh.faces).all() and np.allclose(back["_ERROR_0"] * 255, levels)
    assert back["doc"]["extensionsRequired"] == ["KHR_mesh_quantization"]
    assert all(v.get("byteStride", 4) % 4 == 0 and v["byteOffset"] % 4 == 0 for v in back["doc"]["bufferViews"])
    assert len(data) % 4 == 0 and int.from_bytes(data[8:12], "little") == len(data)
    points = read_glb(glb_bytes(mesh.vertices))
    assert points["faces"] is None and points["doc"]["meshes"][0]["primitives"][0]["mode"] == 0
    with pytest.raises(ValueError, match="uint8"):
        glb_bytes(mesh.vertices, mesh.faces, {"_ERROR_0": np.zeros(len(mesh.vertices))})
    with pytest.raises(ValueError, match="indices below"):
        glb_bytes(mesh.vertices, mesh.faces + len(mesh.vertices))


def test_our_gzipped_glb_is_smaller_than_trimesh_export_of_the_same_coloured_mesh_gzipped():
    mesh = trimesh.creation.icosphere(subdivisions=5)  # 20 480 triangles, in trimesh's order
    rng = np.random.default_rng(0)
    shuffle = rng.permutation(len(mesh.faces))  # as a decimated mesh comes: no order to its triangles
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[shuffle], process=False)
    levels = error_levels(np.abs(mesh.vertices[:, 2]) * 0.1, 0.1)
    ours = gzip.compress(glb_bytes(*spatial_order(mesh.vertices, mesh.faces, {"_ERROR_0": levels})), mtime=0)
    coloured = trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_colors=error_colors(levels / 256 * 0.1, 0.1),
                               process=False)
    theirs = gzip.compress(coloured.export(file_type="glb"), mtime=0)
    assert len(ours) < 0.8 * len(theirs)
    # the reordering keeps the shape: the same triangles, each vertex with its value
    v, f, val = spatial_order(mesh.vertices, mesh.faces, {"_ERROR_0": levels})
    assert sorted(map(tuple, np.sort(np.round(v[f], 9), axis=1).reshape(len(f), -1))) == \
        sorted(map(tuple, np.sort(np.round(mesh.vertices[mesh.faces], 9), axis=1).reshape(len(f), -1)))
    assert (val["_ERROR_0"] == error_levels(np.abs(v[:, 2]) * 0.1, 0.1)).all()


def test_error_levels_pick_the_colours_of_the_static_pictures():
    d = np.array([0.0, 0.004, 0.05, 0.0999, 0.1, 0.7, np.inf])
    from reports.viewer import colour_map

    lut = np.frombuffer(bytes.fromhex(colour_map()), np.uint8).reshape(-1, 3)
    assert (lut[error_levels(d, 0.1)] == error_colors(d, 0.1)[:, :3]).all()
    assert error_levels(d, 0.1)[-3:].tolist() == [255, 255, 255]


def test_a_scene_view_colours_accuracy_on_the_mesh_and_completeness_on_the_gt(tmp_path):
    meshes = results(tmp_path)
    write_report(tmp_path)
    doc = _view_doc(tmp_path / "plots" / "s0" / VIEW_FILE)
    assert doc["clip_m"] == CLIP_FACTOR * THRESHOLD and doc["threshold_m"] == THRESHOLD
    assert [m["method"] for m in doc["methods"]] == ["floater", "good"]
    assert doc["methods"][0]["fscore"] == pytest.approx(0.6) and doc["methods"][1]["prec"] == pytest.approx(0.9)
    assert doc["up"] == [0.0, 0.0, 1.0] and doc["key_frames"][0]["eye"] == [0.0, 0.0, 1.2]
    floater = _glb(doc["methods"][0]["glb"])
    assert len(floater["faces"]) == len(meshes["floater"].faces)  # small meshes are kept whole
    levels = np.round(floater["_ERROR_0"] * 255)
    plate = np.abs(floater["positions"][:, 2] - 0.5) < 0.02
    assert plate.sum() == 8 and (levels[plate] == 255).all() and (levels[~plate] == 0).all()
    gt = _glb(doc["gt"]["glb"])
    good = np.round(gt["_ERROR_1"] * 255)  # 'good' lacks the ceiling and lies 1 cm above the floor
    v = gt["positions"]
    inner_top = (v[:, 2] > 2.5 - 1e-3) & (np.abs(v[:, :2]).max(axis=1) < 1.0)
    assert inner_top.any() and (good[inner_top] == 255).all()
    assert (good[v[:, 2] < 1e-3] == error_levels(np.array([0.01]), CLIP_FACTOR * THRESHOLD)[0]).all()


def test_big_meshes_are_decimated_to_fit_the_scene_budget(tmp_path, monkeypatch):
    import reports.viewer as viewer

    monkeypatch.setattr(viewer, "MAX_TRIANGLES", 2000)  # the real limits, scaled down for a fast test
    monkeypatch.setattr(viewer, "MAX_SCENE_BYTES", 25_000)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=2.0)  # 5 120 triangles
    rows = []
    for i in range(2):
        d = tmp_path / f"m{i}"
        d.mkdir()
        sphere.export(d / "mesh.ply")
        rows.append({"method": f"m{i}", "result_dir": str(d), "protocol": "atlas", "fscore": 0.5})
    sphere.export(tmp_path / "gt.ply")
    view = scene_view(rows, tmp_path / "gt.ply", tmp_path / "plots", "tiny", "big", [camera()], (2, 1.0))
    assert view["bytes"] <= 25_000
    assert all(0 < n < 2000 for n in view["triangles"].values())  # three meshes at the cap would not fit
    monkeypatch.setattr(viewer, "MAX_SCENE_BYTES", 1000)
    with pytest.raises(ValueError, match="does not fit"):
        scene_view(rows, tmp_path / "gt.ply", tmp_path / "plots", "tiny", "big", [camera()], (2, 1.0))


def add_cloud(out) -> trimesh.PointCloud:
    """A row 'cloud' as `reconbench score` stores a PLY without faces: points on the GT room."""
    pts = trimesh.PointCloud(room().sample(2000, seed=0))
    d = out / "cloud" / "s0"
    d.mkdir(parents=True)
    (d / "mesh.ply").write_bytes(pts.export(file_type="ply"))
    row = json.loads((out / "good" / "s0" / "metrics.json").read_text())
    row["row"].update(method="cloud", label="cloud (external)", external=True)
    (d / "metrics.json").write_text(json.dumps(row))
    return pts


def test_a_point_cloud_result_is_drawn_as_points_and_a_second_report_keeps_the_view(tmp_path):
    results(tmp_path)
    pts = add_cloud(tmp_path)
    first = write_report(tmp_path)
    path = tmp_path / "plots" / "s0" / VIEW_FILE
    doc = _view_doc(path)
    cloud = next(m for m in doc["methods"] if m["method"] == "cloud")
    assert cloud["kind"] == "points" and cloud["count"] == len(pts.vertices)
    back = _glb(cloud["glb"])
    assert back["faces"] is None and np.round(back["_ERROR_0"] * 255).max() == 0  # on the GT: the bottom colour
    written = path.stat().st_mtime_ns
    again = write_report(tmp_path)  # `reconbench report` on the same rows: the view kept, still on the page
    assert again["scenes"]["s0"]["cached"] and again["scenes"]["s0"]["view"] == first["scenes"]["s0"]["view"]
    assert path.stat().st_mtime_ns == written
    assert 'data-src="plots/s0/view.js"' in (tmp_path / "report.html").read_text()


def test_no_pictures_writes_no_view(tmp_path):
    results(tmp_path)
    write_report(tmp_path, pictures=False)
    assert not list(tmp_path.rglob(VIEW_FILE)) and "rb-view" not in (tmp_path / "report.html").read_text()


# ------------------------------------------------------------------ the page in a real browser
class DevTools:
    """Chromium headless with the DevTools protocol on a pipe (--remote-debugging-pipe: the
    browser reads commands on fd 3 and answers on fd 4, NUL-terminated JSON), one page."""

    def __init__(self, profile, size=(1280, 1400)):
        to_browser, self._write = os.pipe()
        self._read, from_browser = os.pipe()
        # above 4, so that putting them at 3 and 4 in the child overwrites neither
        high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (to_browser, from_browser)]
        os.close(to_browser)
        os.close(from_browser)
        to_browser, from_browser = high

        def fds():
            os.dup2(to_browser, 3)
            os.dup2(from_browser, 4)

        flags = [f for f in FLAGS if not f.startswith("--virtual-time")]
        self.proc = subprocess.Popen([CHROMIUM, *flags, f"--user-data-dir={profile}", "--remote-debugging-pipe",
                                      f"--window-size={size[0]},{size[1]}", "about:blank"], preexec_fn=fds,
                                     pass_fds=(3, 4), stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        os.close(to_browser)
        os.close(from_browser)
        self._buf, self._id, self.events = b"", 0, []
        target = next(t for t in self.call("Target.getTargets")["targetInfos"] if t["type"] == "page")
        self.session = self.call("Target.attachToTarget", targetId=target["targetId"], flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable", session=True)

    def _message(self) -> dict:
        while b"\0" not in self._buf:
            chunk = os.read(self._read, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed its DevTools pipe")
            self._buf += chunk
        text, self._buf = self._buf.split(b"\0", 1)
        return json.loads(text)

    def call(self, method, session=False, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        os.write(self._write, json.dumps(msg).encode() + b"\0")
        while True:
            got = self._message()
            if got.get("id") == self._id:
                if "error" in got:
                    raise RuntimeError(f"{method}: {got['error']}")
                return got["result"]
            self.events.append(got)

    def js(self, expression):
        got = self.call("Runtime.evaluate", session=True, expression=expression, returnByValue=True,
                        awaitPromise=True)
        if "exceptionDetails" in got:
            raise RuntimeError(f"{expression}: {got['exceptionDetails']}")
        return got["result"].get("value")

    def wait(self, expression, timeout_s=60.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.js(expression):
                return
            time.sleep(0.1)
        raise TimeoutError(f"{expression} still false after {timeout_s} s")

    def screenshot(self) -> np.ndarray:
        data = self.call("Page.captureScreenshot", session=True, format="png")["data"]
        return np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))

    def drag(self, x0, y0, dx, dy, steps=8):
        self.call("Input.dispatchMouseEvent", session=True, type="mouseMoved", x=x0, y=y0)
        self.call("Input.dispatchMouseEvent", session=True, type="mousePressed", x=x0, y=y0, button="left",
                  buttons=1, clickCount=1)
        for i in range(1, steps + 1):
            self.call("Input.dispatchMouseEvent", session=True, type="mouseMoved", x=x0 + dx * i / steps,
                      y=y0 + dy * i / steps, button="left", buttons=1)
        self.call("Input.dispatchMouseEvent", session=True, type="mouseReleased", x=x0 + dx, y=y0 + dy,
                  button="left", buttons=0, clickCount=1)

    def problems(self) -> list[str]:
        """Console errors, uncaught exceptions and error log entries seen so far."""
        out = []
        for e in self.events:
            p = e.get("params", {})
            if e.get("method") == "Runtime.exceptionThrown":
                out.append(json.dumps(p["exceptionDetails"])[:500])
            elif e.get("method") == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(json.dumps(p.get("args"))[:500])
            elif e.get("method") == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(p["entry"].get("text", "")[:500])
        return out

    def close(self):
        try:
            self.call("Browser.close")
        except (RuntimeError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        os.close(self._read)
        os.close(self._write)


def _panels(img: np.ndarray, panels: list[dict]) -> list[np.ndarray]:
    return [img[int(p["y"]):int(p["y"] + p["h"]), int(p["x"]):int(p["x"] + p["w"])] for p in panels]


def _has_colour(panel: np.ndarray, rgb, tol=0.03) -> bool:
    """Some pixel of the panel has the chromaticity of `rgb` (shading scales all channels alike)."""
    px = panel.reshape(-1, 3).astype(float)
    px = px[px.sum(axis=1) > 60]
    target = np.asarray(rgb, float) / max(sum(rgb), 1)
    return bool((np.abs(px / px.sum(axis=1, keepdims=True) - target).max(axis=1) < tol).any())


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install chromium)")
def test_the_3d_view_draws_every_panel_moves_together_and_jumps_to_a_key_frame(tmp_path):
    out = tmp_path / "results"
    results(out, external={"floater"})
    add_cloud(out)
    write_report(out)
    browser = DevTools(tmp_path / "profile")
    try:
        browser.call("Page.navigate", session=True, url=(out / "report.html").as_uri())
        browser.wait("document.readyState === 'complete'")
        browser.js("document.querySelector('.rb-view').scrollIntoView()")
        browser.wait("(v => v && (v.ready || v.error))(window.reconbenchViews.s0)")
        state = browser.js("window.reconbenchViews.s0")
        assert state["error"] is None and state["keyFrames"] == ["0"]
        browser.js("document.querySelector('.rb-view').scrollIntoView()")  # now at its full height
        state["panels"] = browser.js("window.reconbenchViews.s0.panelRects()")
        assert [p["title"] for p in state["panels"]] == [
            "cloud (external): accuracy (points)", "GT: completeness against cloud (external)",
            "floater (external): accuracy", "GT: completeness against floater (external)",
            "good: accuracy", "GT: completeness against good"]
        shot = browser.screenshot()
        Image.fromarray(shot).save(tmp_path / "view.png")  # for a reader of a failure
        before = _panels(shot, state["panels"])
        top, bottom = error_colors(np.array([0.0, 1.0]), 1.0)[:, :3].tolist()
        for panel, share in zip(before, [0.05] + [0.2] * 5):  # drawn, not blank (2 px points cover less)
            assert (panel.reshape(-1, 3) < 250).any(axis=1).mean() > share
        assert _has_colour(before[2], bottom) and _has_colour(before[2], top)  # the floater's plate, the room
        assert _has_colour(before[0], top) and not _has_colour(before[0], bottom)  # points on the GT
        assert not _has_colour(before[5], bottom)  # the overview cuts the ceiling away, as the top picture
        browser.js("var s = document.querySelector('.rb-cut input'); s.value = 100; "
                   "s.dispatchEvent(new Event('input'))")
        whole = _panels(browser.screenshot(), state["panels"])
        assert _has_colour(whole[5], bottom)  # the ceiling 'good' lacks, seen from above
        p = state["panels"][2]
        browser.drag(p["x"] + p["w"] / 2, p["y"] + p["h"] / 2, 120, 40)
        browser.wait(f"window.reconbenchViews.s0.draws > {state['draws']}")
        moved = browser.js("window.reconbenchViews.s0")
        moved["panels"] = browser.js("window.reconbenchViews.s0.panelRects()")
        after = _panels(browser.screenshot(), moved["panels"])
        assert moved["camera"]["position"] != state["camera"]["position"]
        for a, b in zip(before, after):  # every panel follows the one camera
            assert np.abs(a.astype(int) - b.astype(int)).max(axis=2).mean() > 5
        browser.js("Array.from(document.querySelectorAll('.rb-bar button')).find("
                   "b => b.textContent === 'frame 0').click()")
        framed = browser.js("window.reconbenchViews.s0")
        framed["panels"] = browser.js("window.reconbenchViews.s0.panelRects()")
        assert np.allclose(framed["camera"]["position"], [0.0, 0.0, 1.2], atol=1e-6)
        target = np.asarray(framed["camera"]["target"])
        assert target[0] > 0.4 and np.allclose(target[1:], [0.0, 1.2], atol=1e-6)  # looking along +x
        through = _panels(browser.screenshot(), framed["panels"])
        assert np.abs(through[2].astype(int) - after[2].astype(int)).max(axis=2).mean() > 5
        assert browser.problems() == []
    finally:
        browser.close()
