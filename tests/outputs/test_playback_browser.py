"""The Meshcat playback HTML in a real browser: headless Chromium opens it from disk.

The browser is Debian's Chromium (``/usr/bin/chromium``) driven by Playwright
for Python (the ``dev`` extra), not Playwright's own download.  The page's own
console (``console.*`` calls, and the browser's log entries for the page:
failed loads, WebGL/security messages, which Playwright reports as console
messages too), its uncaught exceptions, failed requests and crashes are
recorded from before the navigation starts; every request the page makes is
recorded too, to show that the scene comes from the file alone.

The playback is made here, with the library's API, by a short Section V run
(module-scoped fixture), and the Meshcat that made it is gone before the
browser opens the file.

Without ``/usr/bin/chromium`` or the ``playwright`` package the module skips,
except when ``CI`` is set: CI installs both (see ``.ci/run``), so there a
missing one is a failure.

``python tests/outputs/test_playback_browser.py`` re-makes docs/figures/playback_screenshot.png.
"""

import base64
import gc
import io
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
WIDTH, HEIGHT = 1280, 800
DURATION_S = 0.3  # of the simulated run, and so of the recorded animation

# Chromium's connections are refused by a closed network: the background ones
# (component updates, sync, QUIC probes) are switched off.  WebGL then runs on
# SwiftShader (no GPU).
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
LOAD_TIMEOUT_S = 25  # for the scene to be built; a good load takes 1-5 s
SETTLE_S = 1.5  # then the animation (0.3 s here) plays out and late messages arrive


def require_browser():
    """Playwright's sync API, or a skip (a failure under CI) naming what is missing."""
    missing = []
    if not CHROMIUM.exists():
        missing.append(f"{CHROMIUM} is absent (Debian: apt-get install chromium)")
    try:
        from playwright import sync_api
    except ImportError:
        sync_api = None
        missing.append("the playwright package is not installed (pip install -e '.[dev]')")
    if missing:
        reason = "; ".join(missing)
        if os.environ.get("CI"):
            pytest.fail(f"{reason}, and CI is set: .ci/run must install it")
        pytest.skip(reason)
    return sync_api


# JavaScript probes of the Meshcat viewer (``viewer`` is the page's global).
# The vertex count under each expected object path (0: not built yet), and the animation.
SCENE_STATE_JS = r"""paths => {
  if (typeof viewer === "undefined") return null;
  const node = path => {
    let t = viewer.scene_tree;
    for (const k of path) { t = t.children[k]; if (!t) return null; }
    return t;
  };
  const vertices = paths.map(p => {
    const n = node(p.split("/").filter(s => s).concat(["<object>"]));
    let count = 0;
    if (n && n.object) n.object.traverse(o => {
      const pos = o.geometry && o.geometry.attributes && o.geometry.attributes.position;
      if (pos) count += pos.count;
    });
    return count;
  });
  const c = viewer.renderer.domElement.getBoundingClientRect();
  return {vertices: vertices, animation_s: viewer.animator.duration,
          canvas: [c.left, c.top, c.width, c.height]};
}"""

# Screen box [x0, y0, x1, y1] (CSS pixels, not clipped to the canvas) of the
# vertices of the meshes and lines under a scene path, projected by the camera;
# the subtrees named in ``skip`` are left out.
SCREEN_BOX_JS = r"""([path, skip]) => {
  let t = viewer.scene_tree;
  for (const k of path) t = t.children[k];
  const root = t.object;
  const skipped = new Set(skip.map(k => t.children[k] && t.children[k].object));
  root.updateMatrixWorld(true);
  const v = new root.position.constructor();  // a THREE.Vector3
  const b = {min: [Infinity, Infinity], max: [-Infinity, -Infinity]};
  const visit = o => {
    if (skipped.has(o)) return;
    const pos = (o.isMesh || o.isLine) && o.geometry.attributes.position;
    if (pos) for (let i = 0; i < pos.count; i++) {
      v.fromBufferAttribute(pos, i).applyMatrix4(o.matrixWorld).project(viewer.camera);
      for (let k = 0; k < 2; k++) {
        b.min[k] = Math.min(b.min[k], v.getComponent(k));
        b.max[k] = Math.max(b.max[k], v.getComponent(k));
      }
    }
    o.children.forEach(visit);
  };
  visit(root);
  const c = viewer.renderer.domElement.getBoundingClientRect();
  return [c.left + (b.min[0] + 1) / 2 * c.width, c.top + (1 - b.max[1]) / 2 * c.height,
          c.left + (b.max[0] + 1) / 2 * c.width, c.top + (1 - b.min[1]) / 2 * c.height];
}"""

WEBGL_RENDERER_JS = """() => { const g = viewer.renderer.getContext();
  const x = g.getExtension('WEBGL_debug_renderer_info');
  return x ? g.getParameter(x.UNMASKED_RENDERER_WEBGL) : g.getParameter(g.RENDERER); }"""

CAMERA_JS = """() => [viewer.camera.position.toArray(), viewer.controls.target.toArray()]"""

NEXT_FRAMES_JS = """n => new Promise(done => {
  const f = () => --n ? requestAnimationFrame(f) : done(); requestAnimationFrame(f); })"""


def object_paths(html: str):
    """The paths of every ``set_object`` command the StaticHtml embeds."""
    paths = []
    for blob in re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html):
        data = base64.b64decode(blob)
        if b"\xaaset_object" not in data[:40]:
            continue
        i = data.index(b"\xa4path") + 5  # msgpack: fixstr "path", then a str
        head = data[i]
        if 0xA0 <= head <= 0xBF:
            n, i = head & 0x1F, i + 1
        elif head == 0xD9:
            n, i = data[i + 1], i + 2
        else:
            n, i = int.from_bytes(data[i + 1:i + 3], "big"), i + 3
        paths.append(data[i:i + n].decode())
    return paths


@dataclass
class Playback:
    html: Path
    camera: np.ndarray  # what frame_run set (world frame, z up)
    target: np.ndarray


def make_playback(folder: Path, frame=True, duration_s=DURATION_S) -> Playback:
    """A short Section V run recorded in Meshcat, with its paths and (``frame``)
    the opening camera on the arm and its path, saved as ``playback.html``."""
    from pydrake.geometry import Meshcat

    from drake_anc.outputs.playback import add_paths, frame_run, prepare_scene
    from drake_anc.resolution import resolve
    from drake_anc.run import simulate
    from drake_anc.scenario import load_scenario

    meshcat = Meshcat()
    prepare_scene(meshcat)
    result = simulate(resolve(load_scenario(data=f"duration: {duration_s}")), meshcat=meshcat, record=True)
    assert not result.diverged, result.divergence
    add_paths(meshcat, result.logs)
    camera = target = np.full(3, np.nan)
    if frame:
        camera, target = frame_run(meshcat, result)
    folder.mkdir(parents=True, exist_ok=True)
    html = folder / "playback.html"
    html.write_text(meshcat.StaticHtml())
    del meshcat, result  # the file must stand alone: no Meshcat server behind it
    gc.collect()
    return Playback(html=html, camera=camera, target=target)


def as_image(png: bytes) -> np.ndarray:
    """A PNG as an (H, W, 3) uint8 array."""
    import matplotlib.image
    rgb = matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3]
    return np.round(rgb * 255).astype(np.uint8)


@dataclass
class Visit:
    html: Path
    expected_objects: list
    ready: bool = False
    load_s: float = float("nan")
    state: dict = None
    webgl: str = None
    camera: list = None  # the page's camera position and orbit target (Meshcat's y-up frame)
    errors: list = field(default_factory=list)  # console errors, uncaught exceptions, failed loads, crashes
    others: list = field(default_factory=list)  # the page's other messages, for the record
    requests: list = field(default_factory=list)  # every URL the page asked for (data: URLs counted)
    websockets: list = field(default_factory=list)
    screenshot: Path = None  # the page as it opens (after its animation), a PNG
    shot: np.ndarray = None
    shot_without_robot: np.ndarray = None
    shot_bare: np.ndarray = None  # without the robot and the paths
    robot_box: list = None
    arm_box: list = None  # the robot without its base link (the pedestal)
    path_box: list = None


def visit(html: Path, work: Path, settle_s=SETTLE_S) -> Visit:
    """Open ``html`` from disk, record what the page says, wait for the scene
    and ``settle_s`` more (the animation plays), screenshot it with everything,
    without the robot, without robot and paths."""
    sync_api = require_browser()
    out = Visit(html=html, expected_objects=object_paths(html.read_text()))
    work.mkdir(parents=True, exist_ok=True)

    def on_console(message):
        loc = message.location
        text = f"console.{message.type}: {message.text} {loc.get('url', '')}:{loc.get('lineNumber')}"
        (out.errors if message.type in ("error", "assert") else out.others).append(text)

    with sync_api.sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            work / "profile",  # a fresh user data dir
            executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS, headless=True,
            viewport={"width": WIDTH, "height": HEIGHT}, device_scale_factor=1)
        try:
            page = context.pages[0] if context.pages else context.new_page()
            page.on("console", on_console)
            page.on("pageerror", lambda e: out.errors.append(f"uncaught: {e.stack or e.message}"))
            page.on("crash", lambda _: out.errors.append("the page crashed"))
            page.on("requestfailed", lambda r: out.errors.append(f"failed load: {r.url[:200]} {r.failure}"))
            page.on("request", lambda r: out.requests.append(r.url))
            page.on("websocket", lambda ws: out.websockets.append(ws.url))
            start = time.monotonic()
            page.goto(html.resolve().as_uri())
            try:
                page.wait_for_function(
                    f"paths => {{ const s = ({SCENE_STATE_JS})(paths);"
                    " return s && s.vertices.every(n => n > 0) && s.animation_s > 0; }",
                    arg=out.expected_objects, polling=250, timeout=LOAD_TIMEOUT_S * 1000)
                out.ready, out.load_s = True, time.monotonic() - start
            except sync_api.TimeoutError:
                pass
            page.wait_for_timeout(settle_s * 1000)
            if out.ready:
                out.state = page.evaluate(SCENE_STATE_JS, out.expected_objects)
                out.webgl = page.evaluate(WEBGL_RENDERER_JS)
                out.camera = page.evaluate(CAMERA_JS)
                out.robot_box = page.evaluate(SCREEN_BOX_JS, [["drake", "robot"], []])
                out.arm_box = page.evaluate(SCREEN_BOX_JS, [["drake", "robot", "puma560"], ["base_link"]])
                out.path_box = page.evaluate(SCREEN_BOX_JS, [["drake", "paths"], []])
                out.screenshot = work / "screenshot.png"
                out.shot = as_image(page.screenshot(path=out.screenshot))
                for hide, attr in ((["drake", "robot"], "shot_without_robot"), (["drake", "paths"], "shot_bare")):
                    page.evaluate(f"viewer.set_property({hide!r}, 'visible', false); viewer.set_dirty()")
                    page.evaluate(NEXT_FRAMES_JS, 3)
                    setattr(out, attr, as_image(page.screenshot()))
            page.wait_for_timeout(200)
        finally:
            context.close()
    return out


@pytest.fixture(scope="module")
def playback(tmp_path_factory):
    require_browser()
    return make_playback(tmp_path_factory.mktemp("playback"))


@pytest.fixture(scope="module")
def page_visit(playback, tmp_path_factory):
    return visit(playback.html, tmp_path_factory.mktemp("chromium"))


def page_messages(v: Visit) -> str:
    return ("page errors:\n  " + "\n  ".join(v.errors or ["(none)"])
            + "\nother page messages (warnings, info, logs):\n  " + "\n  ".join(v.others or ["(none)"]))


def changed(a, b, threshold=24):
    """The pixels where two screenshots differ."""
    return np.abs(a.astype(int) - b.astype(int)).max(axis=2) > threshold


def test_without_the_browser_these_tests_skip_saying_why_and_fail_under_ci(monkeypatch, tmp_path):
    """What the README says of these tests (issue 16, item 10: it did not say
    that they need Chromium, and they skipped without it), as they do it."""
    readme = (REPO / "README.md").read_text()
    assert str(CHROMIUM) in readme and "apt-get install chromium" in readme and "`CI=true`" in readme
    monkeypatch.setattr(sys.modules[__name__], "CHROMIUM", tmp_path / "chromium")
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match=f"{tmp_path / 'chromium'} is absent"):
        require_browser()
    monkeypatch.setenv("CI", "true")
    with pytest.raises(BaseException) as outcome:  # a skip here must fail this test, not skip it
        require_browser()
    assert outcome.type is pytest.fail.Exception and "and CI is set: .ci/run must install it" in str(outcome.value)


def test_page_has_no_console_errors_or_uncaught_exceptions(page_visit):
    print(page_messages(page_visit))  # so warnings are on record too (pytest -rP)
    assert not page_visit.errors, page_messages(page_visit)


def test_scene_is_built_from_the_file_alone(page_visit):
    assert page_visit.ready, (
        f"the scene was not built within {LOAD_TIMEOUT_S} s\n" + page_messages(page_visit))
    objects = page_visit.expected_objects
    assert any(p.endswith("paths/desired") for p in objects)
    assert any(p.endswith("paths/actual") for p in objects)
    assert sum("/puma560/link6" in p for p in objects) >= 1
    assert page_visit.state["animation_s"] == pytest.approx(DURATION_S, abs=0.05)
    # Nothing but the file itself and the data: URLs embedded in it, no server.
    page = page_visit.html.resolve().as_uri()
    elsewhere = [u[:100] for u in page_visit.requests if u != page and not u.startswith("data:")]
    assert not elsewhere and not page_visit.websockets, (elsewhere, page_visit.websockets)
    assert page_visit.webgl  # the viewer's WebGL context (SwiftShader, without a GPU)
    print(f"scene built in {page_visit.load_s:.1f} s; WebGL renderer: {page_visit.webgl}")


def test_screenshot_shows_the_robot(page_visit):
    assert page_visit.ready, "no screenshot: the scene was not built\n" + page_messages(page_visit)
    shot, bare = page_visit.shot, page_visit.shot_without_robot
    assert shot.shape == (HEIGHT, WIDTH, 3)
    assert page_visit.screenshot.stat().st_size > 10_000
    print(f"screenshot: {page_visit.screenshot}")
    left, top, width, height = page_visit.state["canvas"]
    assert (left, top, width, height) == (0, 0, WIDTH, HEIGHT)  # the canvas fills the page
    canvas = shot[top:top + height, left:left + width].reshape(-1, 3).astype(np.int32)
    colours = len(np.unique(canvas[:, 0] << 16 | canvas[:, 1] << 8 | canvas[:, 2]))
    assert colours > 500, f"canvas nearly blank: {colours} distinct colours"

    # The robot's own pixels: those that change when only the robot is hidden.
    robot = changed(shot, bare)
    assert robot.sum() > 2000, f"only {robot.sum()} pixels depend on the robot"
    x0, y0, x1, y1 = page_visit.robot_box
    ys, xs = np.nonzero(robot)
    inside = (xs >= x0 - 2) & (xs <= x1 + 2) & (ys >= y0 - 2) & (ys <= y1 + 2)
    assert inside.mean() > 0.99, "pixels changed outside the robot's projected box"
    r, g, b = (shot[robot].astype(int)).T
    orange = (r > 120) & (r - b > 90) & (g > 0.35 * r) & (g < 0.8 * r)  # wrist_orange, lit
    light = (r > 150) & (abs(r - g) < 20) & (abs(g - b) < 25)  # link_grey, lit
    dark = (r < 90) & (abs(r - b) < 30)  # joints and pedestal
    counts = {"orange wrist": orange.sum(), "light grey links": light.sum(),
              "dark joints/pedestal": dark.sum()}
    assert counts["orange wrist"] > 30 and counts["light grey links"] > 300 \
        and counts["dark joints/pedestal"] > 300, counts


# The framed view, on pixels.  Meshcat's default camera (a few metres away)
# shows the arm and its path in 24 % of the canvas height and 0.7 % of its
# area (1280 x 800); framed by frame_run, 74 % and 8 %.
MIN_HEIGHT_FILLED = 0.5  # of the canvas height, by the box of the arm's and the paths' pixels
MIN_AREA_COVERED = 0.06  # of the canvas, by the arm's and the paths' own pixels


def test_playback_opens_on_the_camera_frame_run_set(playback, page_visit):
    assert page_visit.ready, "the scene was not built\n" + page_messages(page_visit)
    # Meshcat's camera lives in a y-up frame: (x, y, z) -> (x, z, -y).
    y_up = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    position, target = page_visit.camera
    assert np.allclose(position, y_up @ playback.camera, atol=1e-6), (position, playback.camera)
    assert np.allclose(target, y_up @ playback.target, atol=1e-6), (target, playback.target)


def test_arm_and_its_path_fill_the_opening_view(page_visit):
    assert page_visit.ready, "no screenshot: the scene was not built\n" + page_messages(page_visit)
    # Measured on the pixels that change when the robot and the paths are hidden.
    shown = changed(page_visit.shot, page_visit.shot_bare)
    ys, xs = np.nonzero(shown)
    height, area = (ys.max() - ys.min() + 1) / HEIGHT, shown.mean()
    path_pixels = changed(page_visit.shot_without_robot, page_visit.shot_bare).sum()
    print(f"arm and paths: {height:.0%} of the height, {area:.1%} of the canvas; "
          f"{path_pixels} path pixels")
    assert height >= MIN_HEIGHT_FILLED and area >= MIN_AREA_COVERED, (
        f"the arm and its path fill {height:.0%} of the view's height (at least {MIN_HEIGHT_FILLED:.0%}) "
        f"and cover {area:.1%} of it (at least {MIN_AREA_COVERED:.0%})")
    # The paths are drawn (the robot may hide some of them, not all).
    assert path_pixels > 50, f"only {path_pixels} pixels show the paths"
    # The arm (its links; the pedestal below may be cut) and the paths are whole in the view.
    for name, (x0, y0, x1, y1) in (("arm", page_visit.arm_box), ("paths", page_visit.path_box)):
        assert x0 >= 0 and y0 >= 0 and x1 <= WIDTH and y1 <= HEIGHT, f"the {name} leaves the view"


def save_readme_screenshot(path=REPO / "docs" / "figures" / "playback_screenshot.png"):
    """Re-make the README's picture of the playback as it opens (after its
    animation: a 6 s run, long enough for the paths to show)."""
    import matplotlib.image
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        v = visit(make_playback(tmp / "run", duration_s=6.0).html, tmp / "chromium", settle_s=7.0)
        if not v.ready or v.errors:
            sys.exit(page_messages(v))
        path.parent.mkdir(parents=True, exist_ok=True)
        matplotlib.image.imsave(path, v.shot)
        print(f"wrote {path}")


if __name__ == "__main__":
    save_readme_screenshot()
