"""The 3-D viewer: meshes, the self-contained HTML animation, and the live meshcat server on 127.0.0.1.

The ``browser`` tests render in a real headless Chromium (Debian's ``/usr/bin/chromium``, driven through the
playwright package, SwiftShader WebGL) and look at the pixels. They are skipped, with the reason, only when no
Chromium or no playwright is installed. Set ``PINADAPT_CHROMIUM`` to use another Chromium binary, and
``PINADAPT_VIEWER_SHOTS`` to a folder to keep the screenshots (``viewer_puma3.png``, ``viewer_ur5.png``, ...).
"""

from __future__ import annotations

import io
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pinadapt import viewer
from pinadapt.exceptions import InvalidParameterError
from pinadapt.model import load_robot
from pinadapt.result import SimulationResult

CHROMIUM_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-gpu-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 800, "height": 600}
DEG = np.pi / 180.0


# ---------------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def puma():
    return load_robot("puma3")


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def puma_motion(n: int = 101):
    """(0, 45, 45) deg to (90, -45, 135) deg in 1 s; the reference leads by up to 0.25 rad mid-way."""
    t = np.linspace(0.0, 1.0, n)
    a, b = np.array([0.0, 45.0, 45.0]) * DEG, np.array([90.0, -45.0, 135.0]) * DEG
    q = a + (b - a) * t[:, None]
    q_ref = q + 0.25 * np.sin(np.pi * t)[:, None] * np.array([-1.0, 0.6, -0.6])
    return t, q, q_ref


def ur5_motion(n: int = 61):
    t = np.linspace(0.0, 2.0, n)
    a = np.array([0.3, -1.9, 1.9, -1.6, -1.57, 0.0])
    b = np.array([1.6, -1.2, 1.2, -1.6, -1.57, 1.0])
    s = (t / t[-1])[:, None]
    q = a + (b - a) * s
    q_ref = q + 0.2 * np.sin(np.pi * s)
    return t, q, q_ref


def _find_chromium() -> str | None:
    for c in (os.environ.get("PINADAPT_CHROMIUM"), "/usr/bin/chromium"):
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return c
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


@pytest.fixture(scope="module")
def chromium(tmp_path_factory):
    """A headless Chromium (fresh profile) as a playwright browser context; blocks every network request."""
    exe = _find_chromium()
    if exe is None:
        pytest.skip("no Chromium browser found (apt-get install chromium, or set PINADAPT_CHROMIUM)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright python package is not installed (pip install playwright; no browser download)")
    pw = sync_playwright().start()
    profile = tmp_path_factory.mktemp("chromium-profile")
    ctx = pw.chromium.launch_persistent_context(
        str(profile),
        executable_path=exe,
        headless=True,
        args=CHROMIUM_FLAGS,
        ignore_default_args=["--headless"],
        viewport=VIEWPORT,
    )
    ctx.external_requests = []

    def route(r):
        url = r.request.url
        if url.startswith(("file:", "data:", "blob:", "http://127.0.0.1:")):
            r.continue_()
        else:  # the HTML must not need the network
            ctx.external_requests.append(url)
            r.abort()

    ctx.route("**/*", route)
    try:
        yield ctx
    finally:
        ctx.close()
        pw.stop()


def _save_shot(png: bytes, name: str) -> None:
    folder = os.environ.get("PINADAPT_VIEWER_SHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / name).write_bytes(png)


# ---------------------------------------------------------------------------------------------------- page helpers
JS_COUNT_MESHES = """(path) => {
  let n = 0;
  const node = viewer.scene_tree.find(path);
  node.object.traverse(o => { if (o.isMesh) n++; });
  return n;
}"""

JS_SCREEN_BOX = """(path) => {
  const T = MeshCat.THREE;
  const obj = viewer.scene_tree.find(path).object;
  obj.updateWorldMatrix(true, true);
  viewer.camera.updateMatrixWorld();
  const box = new T.Box3().setFromObject(obj);
  const w = viewer.renderer.domElement.clientWidth, h = viewer.renderer.domElement.clientHeight;
  const xs = [], ys = [];
  for (let i = 0; i < 8; i++) {
    const x = i & 1 ? box.max.x : box.min.x, y = i & 2 ? box.max.y : box.min.y, z = i & 4 ? box.max.z : box.min.z;
    const v = new T.Vector3(x, y, z).project(viewer.camera);
    xs.push((v.x + 1) / 2 * w); ys.push((1 - v.y) / 2 * h);
  }
  return [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)];
}"""

JS_SCENE_POSITION = """(path) => {
  const T = MeshCat.THREE;
  const obj = viewer.scene_tree.find(path).object;
  obj.updateWorldMatrix(true, false);
  const p = new T.Vector3();
  obj.getWorldPosition(p);
  viewer.scene.updateMatrixWorld();
  viewer.scene.worldToLocal(p);  // meshcat's z-up world
  return [p.x, p.y, p.z];
}"""

JS_SEEK_LIVE = """(t) => {
  const a = viewer.animator;
  a.pause();
  a.actions.forEach(x => { x.enabled = true; x.paused = false; x.play(); });
  a.seek(t);
}"""

ROBOT = ["meshcat", "pinadapt", "robot"]


JS_FRAMES = """(n) => new Promise(done => {
  const step = () => (--n > 0 ? requestAnimationFrame(step) : done());
  requestAnimationFrame(step);
})"""


def _frames(page, n: int = 2) -> None:
    """Let the page render ``n`` animation frames."""
    page.evaluate(JS_FRAMES, n)


def _image(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(np.int16)


def _set_visible(page, path, visible: bool) -> None:
    page.evaluate("([p, v]) => { viewer.scene_tree.find(p).object.visible = v; viewer.set_dirty(); }", [path, visible])
    _frames(page)


def _robot_pixels(page) -> tuple[np.ndarray, np.ndarray]:
    """(screenshot, mask of the pixels the robot covers): the shot against the same scene with the robot hidden."""
    _frames(page)
    shot = _image(page)
    _set_visible(page, ROBOT, False)
    without = _image(page)
    _set_visible(page, ROBOT, True)
    return shot, np.abs(shot - without).sum(axis=2) > 40


def _check_robot_drawn(page, mask: np.ndarray, min_fraction: float) -> None:
    """Enough pixels, and nearly all of them inside the robot's projected bounding box."""
    h, w = mask.shape
    n = int(mask.sum())
    assert n > min_fraction * h * w, f"only {n} robot pixels ({n / (h * w):.2%})"
    x0, y0, x1, y1 = page.evaluate(JS_SCREEN_BOX, ROBOT)
    x0, y0 = max(int(x0) - 3, 0), max(int(y0) - 3, 0)
    x1, y1 = min(int(np.ceil(x1)) + 3, w), min(int(np.ceil(y1)) + 3, h)
    assert x1 - x0 > 20 and y1 - y0 > 20, "the robot's projected box is off-screen or degenerate"
    inside = int(mask[y0:y1, x0:x1].sum())
    assert inside > 0.97 * n, f"{n - inside} robot pixels outside its projected box {x0, y0, x1, y1}"


def _wait_for_meshes(page, expected: int, timeout_ms: int = 30000) -> None:
    page.wait_for_function(
        f"() => typeof viewer !== 'undefined' && ({JS_COUNT_MESHES})({ROBOT!r}) >= {expected}", timeout=timeout_ms
    )


# ---------------------------------------------------------------------------------------------------- geometry
def test_puma_primitives_become_meshes(puma):
    meshes = viewer.robot_meshes(puma)
    assert len(meshes) == len(puma.visual_model.geometryObjects) == 7
    for name, parts in meshes.items():
        assert len(parts) == 1, name
        p = parts[0]
        assert p.vertices.dtype == np.float32 and p.faces.dtype == np.uint32
        assert p.faces.max() < len(p.vertices)
        np.testing.assert_allclose(np.linalg.norm(p.normals, axis=1), 1.0, atol=1e-5)
    # the base: a cylinder r = 0.09, length 0.6 along z, centred (coal's convention)
    v = meshes["base_link_0"][0].vertices
    np.testing.assert_allclose(v.min(axis=0), [-0.09, -0.09, -0.3], atol=2e-3)
    np.testing.assert_allclose(v.max(axis=0), [0.09, 0.09, 0.3], atol=2e-3)
    # colours from the URDF materials (upper arm orange)
    np.testing.assert_allclose(meshes["link2_0"][0].color, [0.95, 0.55, 0.15, 1.0], atol=1e-6)


def test_cylinder_rims_stay_sharp(puma):
    """Cap normals point along the axis, side normals radially (no smoothing across the rim)."""
    p = viewer.robot_meshes(puma)["base_link_0"][0]
    axial = np.abs(p.normals[:, 2])
    assert np.all((axial > 0.999) | (axial < 1e-3))


def test_multi_material_dae_keeps_every_part(ur5):
    """ur5's shoulder.dae has three sub-meshes in three colours: all of them are drawn, each in its colour."""
    meshes = viewer.robot_meshes(ur5)
    parts = meshes["shoulder_link_0"]
    assert len(parts) == 3
    assert len({tuple(np.round(p.color, 3)) for p in parts}) == 3
    # the same extent as the mesh Pinocchio (coal) loaded
    for go in ur5.visual_model.geometryObjects:
        ours = np.vstack([p.vertices for p in meshes[go.name]])
        theirs = np.asarray(go.geometry.vertices())
        np.testing.assert_allclose(ours.min(axis=0), theirs.min(axis=0), atol=1e-4)
        np.testing.assert_allclose(ours.max(axis=0), theirs.max(axis=0), atol=1e-4)


def test_stick_figure_without_visuals(puma):
    bare = puma.copy()
    bare.visual_model = None
    meshes = viewer.robot_meshes(bare)
    assert any(k.startswith("joint_") for k in meshes) and any(k.startswith("link_") for k in meshes)


# ---------------------------------------------------------------------------------------------------- HTML
def test_html_is_self_contained(puma, tmp_path):
    t, q, q_ref = puma_motion()
    path = viewer.write_html(puma, t, q, q_ref, tmp_path / "puma.html", speed=0.5, loop=False)
    assert path == tmp_path / "puma.html"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["puma.html"]  # no temporary file left
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert "<script src" not in text.lower() and "<link" not in text.lower()
    assert "MeshCat.Viewer" in text and "window.pinadapt" in text
    assert text.count("<script>") == 2  # meshcat's viewer inline, then the scene
    assert '"speed": 0.5' in text and '"loop": false' in text


def test_html_input_checks(puma, tmp_path):
    t, q, q_ref = puma_motion(11)
    with pytest.raises(InvalidParameterError, match="q_ref"):
        viewer.write_html(puma, t, q, q_ref[:, :2], tmp_path / "a.html")
    with pytest.raises(InvalidParameterError, match="strictly increasing"):
        viewer.write_html(puma, t[::-1], q, q_ref, tmp_path / "a.html")
    with pytest.raises(InvalidParameterError, match="speed"):
        viewer.write_html(puma, t, q, q_ref, tmp_path / "a.html", speed=0.0)
    bad = q.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InvalidParameterError, match="finite"):
        viewer.write_html(puma, t, bad, None, tmp_path / "a.html")
    with pytest.raises(InvalidParameterError):
        viewer.write_html(puma, t, q, None, tmp_path)  # a folder
    assert not list(tmp_path.iterdir())


def _fake_result(robot_name: str, t, q, q_ref, *, diverge_at: int | None = None) -> SimulationResult:
    n, nv = len(t), q.shape[1]
    z = np.zeros((n, nv))
    zt = np.zeros((n - 1, nv))
    q = q.copy()
    steps = n - 1
    if diverge_at is not None:
        q[diverge_at:] = np.nan
        steps = diverge_at
    return SimulationResult(
        t=t, q=q, v=z, q_true=q.copy(), v_true=z, q_ref=q_ref, v_ref=z, a_ref=z, tau=zt, tau_cmd=zt, tau_ff=zt,
        tau_fb=zt, saturated=zt.astype(bool), error=z, settings={"robot": robot_name, "controller": "pd"},
        diverged=diverge_at is not None, reason="test" if diverge_at else "", steps=steps,
    )  # fmt: skip


def test_html_from_result(tmp_path, puma):
    t, q, q_ref = puma_motion(51)
    res = _fake_result("puma3", t, q, q_ref)
    res.save(tmp_path / "run.npz")
    res = SimulationResult.load(tmp_path / "run.npz")
    out = viewer.html_from_result(res, None, tmp_path / "run.html")  # robot from result.settings
    text = out.read_text(encoding="utf-8")
    assert "pinadapt: puma3, pd" in text
    # a diverged run is shown up to its last finite sample
    bad = _fake_result("puma3", t, q, q_ref, diverge_at=20)
    out = viewer.html_from_result(bad, puma, tmp_path / "bad.html")
    assert f'"t1": {float(t[19])!r}' in out.read_text(encoding="utf-8")


# ---------------------------------------------------------------------------------------------------- live server
def _listening_sockets(pid: int) -> list[tuple[str, int]]:
    """(address, port) of the TCP sockets process ``pid`` listens on, from /proc (Linux)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            local, state, inode = f[1], f[3], f[9]
            if state != "0A" or inode not in inodes:  # 0A: LISTEN
                continue
            hexaddr, hexport = local.split(":")
            raw = bytes.fromhex(hexaddr)
            if v6:
                raw = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
                addr = socket.inet_ntop(socket.AF_INET6, raw)
            else:
                addr = socket.inet_ntop(socket.AF_INET, raw[::-1])
            out.append((addr, int(hexport, 16)))
    return out


def test_live_host_must_be_loopback(puma):
    for host in ("0.0.0.0", "::", "192.168.1.10", "example.org"):
        with pytest.raises(InvalidParameterError, match="host"):
            viewer.LiveViewer(puma, host=host)


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc to list the server's sockets")
def test_live_server_listens_on_loopback_only_and_stops(puma):
    t, q, q_ref = puma_motion(21)
    with viewer.LiveViewer(puma) as v:
        pid = v.pid
        assert v.url.startswith("http://127.0.0.1:") and v.zmq_url.startswith("tcp://127.0.0.1:")
        v.play(t, q, q_ref, speed=2.0, loop=True)
        v.display(q[5], q_ref[5])
        listening = _listening_sockets(pid)
        http_port = int(v.url.split(":")[2].split("/")[0])
        zmq_port = int(v.zmq_url.rsplit(":", 1)[1])
        assert {p for _, p in listening} >= {http_port, zmq_port}
        for addr, port in listening:
            assert addr.startswith("127.") or addr == "::1", f"server listens on {addr}:{port}"
        try:
            import psutil
        except ImportError:
            psutil = None
        if psutil is not None:
            conns = psutil.Process(pid).net_connections(kind="inet")
            assert {c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN} <= {"127.0.0.1"}
        html = v.static_html()
        assert "MeshCat" in html and len(html) > 100_000
    assert v.closed
    assert not Path(f"/proc/{pid}").exists()  # gone and reaped
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", http_port)) != 0
    v.close()  # idempotent
    with pytest.raises(viewer.ViewerError, match="closed"):
        v.display(q[0])


def test_live_stream_playback_is_not_faster_than_real_time(puma):
    t, q, q_ref = puma_motion(41)
    with viewer.LiveViewer(puma, trails=False) as v:
        start = time.perf_counter()
        v.play(t, q, q_ref, speed=4.0, stream=True, fps=20)  # 1 s of motion at 4x: 0.25 s
        took = time.perf_counter() - start
    # A lower bound only (the player waits between frames); no upper bound: a loaded machine may be slower.
    assert took > 0.2


def test_view_result(puma):
    t, q, q_ref = puma_motion(21)
    v = viewer.view_result(_fake_result("puma3", t, q, q_ref), puma, speed=2.0)
    try:
        assert not v.closed and v.url.startswith("http://127.0.0.1:")
    finally:
        v.close()
    assert v.closed


# ---------------------------------------------------------------------------------------------------- in the browser
@pytest.mark.browser
def test_html_puma_renders_and_moves(chromium, puma, tmp_path):
    t, q, q_ref = puma_motion()
    path = viewer.write_html(puma, t, q, q_ref, tmp_path / "puma.html", loop=False)
    n_parts = sum(len(p) for p in viewer.robot_meshes(puma).values())
    page = chromium.new_page()
    try:
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(path.as_uri())
        page.wait_for_function("() => window.pinadapt && window.pinadapt.ready", timeout=30000)
        _wait_for_meshes(page, n_parts)
        assert page.evaluate(JS_COUNT_MESHES, ROBOT) == n_parts
        assert page.evaluate(JS_COUNT_MESHES, ["meshcat", "pinadapt", "reference"]) == n_parts

        shots = {}
        for ts in (0.0, 0.5, 1.0):
            page.evaluate(f"pinadapt.seek({ts})")
            shots[ts], mask = _robot_pixels(page)
            _check_robot_drawn(page, mask, min_fraction=0.02)
            assert abs(page.evaluate("pinadapt.time()") - ts) < 1e-6

        # it moves: the shots at 0 s and 1 s differ over a large area
        moved = (np.abs(shots[0.0] - shots[1.0]).sum(axis=2) > 40).mean()
        assert moved > 0.02, f"only {moved:.2%} of the pixels changed between t = 0 and t = 1 s"

        # the pose: at 0.5 s, q = (45, 0, 90) deg, the arm is stretched horizontally: the upper arm (box) and the
        # forearm (cylinder) lie at the shoulder's height; and every node sits where Pinocchio puts it
        offset = np.array(page.evaluate("pinadapt.info.offset"))
        page.evaluate("pinadapt.seek(0.5)")
        _frames(page)
        q_half = np.array([45.0, 0.0, 90.0]) * DEG
        data = puma.model.createData()
        pin.forwardKinematics(puma.model, data, q_half)
        pin.updateGeometryPlacements(puma.model, data, puma.visual_model, puma.visual_model.createData())
        z = {}
        for go in puma.visual_model.geometryObjects:
            got = np.array(page.evaluate(JS_SCENE_POSITION, [*ROBOT, go.name])) - offset
            want = (data.oMi[go.parentJoint] * go.placement).translation
            np.testing.assert_allclose(got, want, atol=2e-3, err_msg=go.name)
            z[go.name] = got[2]
        shoulder = puma.frame_position(q_half, "dh1")[2]
        assert abs(z["link2_0"] - shoulder) < 0.2 and abs(z["link3_0"] - shoulder) < 0.2
        assert abs(puma.frame_position(q_half, "tool")[2] - puma.frame_position(q_half, "dh2")[2]) < 0.16
        png = page.screenshot()
        _save_shot(png, "viewer_puma3.png")
        assert not errors, errors
        assert chromium.external_requests == []
    finally:
        page.close()


@pytest.mark.browser
def test_html_ur5_renders(chromium, ur5, tmp_path):
    t, q, q_ref = ur5_motion()
    path = viewer.write_html(ur5, t, q, q_ref, tmp_path / "ur5.html")
    n_parts = sum(len(p) for p in viewer.robot_meshes(ur5).values())
    page = chromium.new_page()
    try:
        page.goto(path.as_uri())
        page.wait_for_function("() => window.pinadapt && window.pinadapt.ready", timeout=30000)
        _wait_for_meshes(page, n_parts)
        assert page.evaluate(JS_COUNT_MESHES, ROBOT) == n_parts  # every DAE sub-mesh is in the scene
        page.evaluate("pinadapt.seek(0.0)")
        first, mask0 = _robot_pixels(page)
        _check_robot_drawn(page, mask0, min_fraction=0.01)
        page.evaluate("pinadapt.seek(1.2)")
        second, mask1 = _robot_pixels(page)
        _check_robot_drawn(page, mask1, min_fraction=0.01)
        assert (mask0 != mask1).mean() > 0.005
        _save_shot(page.screenshot(), "viewer_ur5.png")
        assert chromium.external_requests == []
    finally:
        page.close()


@pytest.mark.browser
def test_live_server_renders(chromium, puma):
    t, q, q_ref = puma_motion()
    n_parts = sum(len(p) for p in viewer.robot_meshes(puma).values())
    with viewer.LiveViewer(puma) as v:
        v.play(t, q, q_ref, loop=True)
        page = chromium.new_page()
        try:
            page.goto(v.url)
            _wait_for_meshes(page, n_parts)
            page.wait_for_function("() => viewer.animator.actions.length > 0", timeout=30000)
            page.evaluate(JS_SEEK_LIVE, 0.0)
            a, mask_a = _robot_pixels(page)
            _check_robot_drawn(page, mask_a, min_fraction=0.02)
            page.evaluate(JS_SEEK_LIVE, 0.9)
            b, mask_b = _robot_pixels(page)
            _check_robot_drawn(page, mask_b, min_fraction=0.02)
            assert (np.abs(a - b).sum(axis=2) > 40).mean() > 0.02
            # a pose sent afterwards replaces the animation
            v.display(np.array([45.0, 0.0, 90.0]) * DEG)
            page.wait_for_function("() => viewer.animator.actions.length === 0", timeout=10000)
            _frames(page)
            c, mask_c = _robot_pixels(page)
            _check_robot_drawn(page, mask_c, min_fraction=0.02)
            _save_shot(page.screenshot(), "viewer_live_puma3.png")
        finally:
            page.close()
    assert v.closed
