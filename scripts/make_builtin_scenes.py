"""Regenerate the built-in scene files under scenes/ (run once; the outputs are committed).

- scene_1, scene_2: the reference code's maps and control sequences
  (../shared/data/reference-scenes), at 0.1 m per pixel;
- scene_3: the paper's square medium-scale scene, which has no published map, designed here;
- pythonrobotics: the landmark demo of PythonRobotics' EKF-SLAM / FastSLAM examples;
- corridor_ring, long_loop: designed here for issue 30 (docs/corridors.md): a ring with a blank
  corridor longer than lidar-2d's range, driven twice, and a 250 m loop with sparse features.

Landmarks of the image scenes are convex obstacle corners seen from the route, spread out by
farthest-point sampling.

Usage: python scripts/make_builtin_scenes.py [PATH_TO_REFERENCE_SCENES]
"""
from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from algorithms.kernels.raycast import visible_landmarks  # noqa: E402
from bench.data.scene import integrate_controls, read_occupancy_image  # noqa: E402

RES = 0.1  # metres per reference pixel


def corner_landmarks(occ, gt, k, max_range, seed=0):
    rows, cols = occ.shape
    pad = np.pad(occ, 1, constant_values=True).astype(int)
    cand = []
    for i in range(2, rows - 2):
        for j in range(2, cols - 2):
            if occ[i, j]:
                continue
            orth = pad[i, j + 1] + pad[i + 2, j + 1] + pad[i + 1, j] + pad[i + 1, j + 2]
            diag = pad[i, j] + pad[i, j + 2] + pad[i + 2, j] + pad[i + 2, j + 2]
            up, down = pad[i + 2, j + 1], pad[i, j + 1]
            left, right = pad[i + 1, j], pad[i + 1, j + 2]
            concave = orth == 2 and (up or down) and (left or right) and diag == 3
            if (orth == 0 and diag == 1) or concave:
                cand.append(((j + 0.5) * RES, (i + 0.5) * RES))
    cand = np.array(cand)
    seen = np.zeros(len(cand), dtype=int)
    for pose in gt[::5]:
        seen += visible_landmarks(occ, 0.0, 0.0, RES, pose, cand, max_range, 2 * np.pi, 2 * RES)
    cand = cand[seen >= 3]
    # farthest-point sampling
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(len(cand)))]
    d = np.linalg.norm(cand - cand[chosen[0]], axis=1)
    while len(chosen) < min(k, len(cand)):
        n = int(np.argmax(d))
        chosen.append(n)
        d = np.minimum(d, np.linalg.norm(cand - cand[n], axis=1))
    out = cand[sorted(chosen, key=lambda c: (cand[c][0], cand[c][1]))]
    return [[round(float(x), 3), round(float(y), 3)] for x, y in out]


def fmt_list(rows, per_line=6):
    items = [f"[{a:g}, {b:g}]" for a, b in rows]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    return "[\n    " + ",\n    ".join(lines) + ",\n]"


def write_reference(ref_dir: Path, key: str, name: str, title: str, description: str, n_landmarks: int):
    data = json.loads((ref_dir / "reference-scenes.json").read_text())
    sc = data["scenes"][key]
    shutil.copyfile(ref_dir / sc["map"], ROOT / "scenes" / f"{name}.png")
    occ = read_occupancy_image(ROOT / "scenes" / f"{name}.png")
    x, y, deg = sc["R_init"]
    controls = [[f * RES, t] for f, t in sc["controls_forward_px_turn_deg"]]
    ctl = np.array(controls, float)
    ctl[:, 1] = np.radians(ctl[:, 1])
    gt = integrate_controls([x * RES, y * RES, math.radians(deg)], ctl)
    lms = corner_landmarks(occ, gt, n_landmarks, data["robot"]["radar_range"] * RES)
    text = f'''title = "{title}"
description = "{description}"
source = "{data['source']}; {sc['map']} at {RES} m per pixel, start R_init = {sc['R_init']} px/deg"
image = "{name}.png"
resolution = {RES}
origin = [0.0, 0.0]
start = [{x * RES:g}, {y * RES:g}, {deg:g}]  # x (m), y (m), heading (deg)
landmarks = {fmt_list(lms, 4)}

[motion]
alphas = {data['motion_model']['alpha1'], data['motion_model']['alpha2'], data['motion_model']['alpha3'], data['motion_model']['alpha4']}

[sensor]
default = "reference"

[route]
dt = 0.1
# [forward (m), turn (deg)] per step; the turn is applied first (as the reference code's Robot.move)
controls = {fmt_list(controls, 8)}
'''
    text = text.replace("alphas = (", "alphas = [").replace(")\n\n[sensor]", "]\n\n[sensor]")
    (ROOT / "scenes" / f"{name}.toml").write_text(text)


def write_scene3():
    size = 25.0
    px = int(size / RES)
    im = Image.new("RGB", (px, px), "white")
    dr = ImageDraw.Draw(im)

    def box(x0, y0, x1, y1):  # metres, y up -> image rows down
        dr.rectangle([int(x0 / RES), int((size - y1) / RES), int(x1 / RES) - 1, int((size - y0) / RES) - 1], fill=(128, 128, 128))

    box(0, 0, size, 0.5)
    box(0, size - 0.5, size, size)
    box(0, 0, 0.5, size)
    box(size - 0.5, 0, size, size)
    box(6.5, 6.5, 18.5, 18.5)  # central block
    for cx, cy in [(12.5, 1.6), (23.4, 12.5), (12.5, 23.4), (1.6, 12.5), (8.0, 5.6), (17.0, 19.4)]:
        box(cx - 0.3, cy - 0.3, cx + 0.3, cy + 0.3)  # pillars off the corridor centre line
    box(18.5, 9.0, 19.5, 10.0)  # a notch on the block
    box(5.5, 15.0, 6.5, 16.0)
    im.save(ROOT / "scenes" / "scene_3.png")
    occ = read_occupancy_image(ROOT / "scenes" / "scene_3.png")
    from bench.data.scene import waypoint_controls

    wps = [[21.5, 3.5], [21.5, 21.5], [3.5, 21.5], [3.5, 3.5], [6.0, 3.5]]
    start = [6.0, 3.5, 0.0]
    ctl = waypoint_controls(np.array([6.0, 3.5, 0.0]), np.array(wps), 0.2, math.radians(15), 0.3)
    gt = integrate_controls(start, ctl)
    lms = corner_landmarks(occ, gt, 20, 21.0)
    text = f'''title = "Scene 3: square, medium scale"
description = "A square loop of 6 m corridors around a 12 m central block, with pillars and notches. The paper's third scene has no published map; this one is designed to sit between scene 1 and scene 2 in size and to close a loop."
source = "designed for fastslam-bench (scripts/make_builtin_scenes.py)"
image = "scene_3.png"
resolution = {RES}
origin = [0.0, 0.0]
start = [6.0, 3.5, 0.0]
landmarks = {fmt_list(lms, 4)}

[motion]
alphas = [0.005, 0.005, 0.01, 0.01]

[sensor]
default = "reference"

[route]
dt = 0.1
speed = 0.2       # metres per step
max_turn = 15.0   # degrees per step
tolerance = 0.3   # metres
waypoints = {fmt_list(wps)}
'''
    (ROOT / "scenes" / "scene_3.toml").write_text(text)


def write_pythonrobotics():
    text = '''title = "PythonRobotics landmark demo"
description = "The landmark world of PythonRobotics' EKF-SLAM and FastSLAM examples: 8 point landmarks, a 10 m circle driven at 1 m/s and 0.1 rad/s in 0.1 s steps for 50 s. No walls: a landmark-only scene."
source = "layout of AtsushiSakai/PythonRobotics SLAM examples (landmarks, speed, yaw rate, time step)"
size = [35.0, 30.0]
resolution = 0.1
origin = [-15.0, -5.0]
start = [0.0, 0.0, 0.0]
landmarks = [
    [10.0, -2.0], [15.0, 10.0], [15.0, 15.0], [10.0, 20.0],
    [3.0, 15.0], [-5.0, 20.0], [-5.0, 5.0], [-10.0, 15.0],
]

[motion]
alphas = [0.005, 0.005, 0.01, 0.01]

[sensor]
default = "lidar-2d"
landmark_range = 20.0
landmark_fov = 360.0
landmark_range_sigma = 0.2
landmark_bearing_sigma = 1.0

[route]
dt = 0.1
# 1 m/s and 0.1 rad/s for 0.1 s: 0.1 m forward and 0.01 rad (0.5729578 deg) per step, 500 steps
controls = [
''' + "".join("    [0.1, 0.5729577951308232],\n" for _ in range(500)) + "]\n"
    (ROOT / "scenes" / "pythonrobotics.toml").write_text(text)


def _draw_scene(name, width, height, boxes, clear=()):
    """A white image of width x height metres with grey boxes, then white ``clear`` boxes
    ((x0, y0, x1, y1) in metres, y up)."""
    im = Image.new("RGB", (int(round(width / RES)), int(round(height / RES))), "white")
    dr = ImageDraw.Draw(im)
    for fill, rects in (((128, 128, 128), boxes), ((255, 255, 255), clear)):
        for x0, y0, x1, y1 in rects:
            dr.rectangle([int(round(x0 / RES)), int(round((height - y1) / RES)),
                          int(round(x1 / RES)) - 1, int(round((height - y0) / RES)) - 1], fill=fill)
    im.save(ROOT / "scenes" / f"{name}.png")


def _ring(width, height, wall, corridor):
    """The outer walls and the central block of a ring corridor ``corridor`` m wide."""
    w, h, t = width, height, wall
    inner = t + corridor
    return [(0, 0, w, t), (0, h - t, w, h), (0, 0, t, h), (w - t, 0, w, h), (inner, inner, w - inner, h - inner)]


SCENE_TEMPLATE = '''title = "{title}"
description = "{description}"
source = "designed for fastslam-bench (scripts/make_builtin_scenes.py)"
image = "{name}.png"
resolution = {res}
origin = [0.0, 0.0]
start = [{sx:g}, {sy:g}, 0]  # x (m), y (m), heading (deg)
landmarks = []

[motion]
alphas = [0.005, 0.005, 0.01, 0.01]

[sensor]
default = "lidar-2d"

[route]
dt = 0.1
speed = 0.2       # metres per step
max_turn = 15.0   # degrees per step
tolerance = 0.3   # metres
waypoints = {waypoints}
'''


def _write_loop_scene(name, title, description, start, route):
    text = SCENE_TEMPLATE.format(title=title, description=description, name=name, res=RES, sx=start[0], sy=start[1],
                                 waypoints=fmt_list(route))
    (ROOT / "scenes" / f"{name}.toml").write_text(text)


def write_corridor_ring():
    """A ring corridor 2.4 m wide round a 51.2 m x 11.2 m block, driven twice. The north side and
    the short sides have door recesses and pillars; the south corridor is blank on both walls for
    its whole 51 m, so for about 30 m of each lap (tests/data/test_corridor_scenes.py) a 12 m sensor
    sees two parallel walls and nothing that fixes the position along them."""
    W, H, t, c = 56.0, 16.0, 0.4, 2.4
    boxes = _ring(W, H, t, c)
    hi = H - t - c  # the block's north face
    clear = []
    for k, x in enumerate(np.arange(5.0, W - 4.0, 4.5)):
        if k % 2 == 0:
            clear.append((x, H - t, x + 1.0, H - 0.1))  # a door recess 0.3 m into the north wall
        else:
            boxes.append((x, hi, x + 0.5, hi + 0.4))  # a pillar on the block's north face
    boxes += [(t, 7.6, t + 0.4, 8.4), (W - t - 0.4, 7.6, W - t, 8.4)]  # one on each short side
    _draw_scene("corridor_ring", W, H, boxes, clear)
    m = t + c / 2  # the corridor's centre line
    corners = [[W - m, m], [W - m, H - m], [m, H - m], [m, m]]
    _write_loop_scene(
        "corridor_ring", "Corridor ring: a blank corridor longer than the range, driven twice",
        "A 2.4 m ring corridor round a 51 m x 11 m block (56 m x 16 m), driven twice counter-clockwise from "
        "the south-west corner (about 270 m). The north and short sides have door recesses and pillars; the "
        "south corridor is blank on both walls for 51 m, so for about 30 m of each lap a 12 m lidar sees two "
        "parallel walls and nothing along them.",
        [m + 2.0, m], corners * 2 + [[m + 2.0, m]])


def write_long_loop():
    """One lap of a long rectangular loop (96 m x 30 m, a 3 m corridor) whose walls carry a pillar
    only every 12-14 m, on alternating walls, and 20 m on past the start: the heading and scale
    errors of the whole lap meet the start at its end."""
    W, H, t, c = 96.0, 30.0, 0.4, 3.0
    boxes = _ring(W, H, t, c)
    lo, hi = t + c, H - t - c
    rng = np.random.default_rng(7)
    for x in np.arange(8.0, W - 8.0, 14.0):  # the long sides
        dx = float(rng.uniform(-2.0, 2.0))
        boxes.append((x + dx, t, x + dx + 0.6, t + 0.5))  # a pillar on the outer south wall
        boxes.append((x - dx + 7.0, hi, x - dx + 7.6, hi + 0.5))  # one on the block's north face
    for y in np.arange(7.0, H - 7.0, 12.0):  # the short sides
        boxes.append((W - t - 0.5, y, W - t, y + 0.6))
        boxes.append((t, y + 5.0, t + 0.5, y + 5.6))
    _draw_scene("long_loop", W, H, boxes)
    m = t + c / 2
    corners = [[W - m, m], [W - m, H - m], [m, H - m], [m, m]]
    _write_loop_scene(
        "long_loop", "Long loop: 250 m round a 96 m x 30 m block, sparse features",
        "One lap of a 3 m corridor round an 89 m x 23 m block (96 m x 30 m), counter-clockwise from the "
        "south-west corner, and 20 m on past the start (about 270 m). A pillar every 12-14 m on alternating "
        "walls: the scan always has one in view, but the heading and scale errors of the whole lap meet the "
        "start at its end.",
        [m + 2.0, m], corners + [[m + 20.0, m]])


if __name__ == "__main__":
    ref = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT.parent / "shared" / "data" / "reference-scenes"
    (ROOT / "scenes").mkdir(exist_ok=True)
    write_reference(ref, "scene-1", "scene_1", "Scene 1: small scale, distinct obstacles",
                    "The paper's small-scale scene (20 m x 10 m) with walls and distinct obstacles, from the reference code's scene1.png.", 16)
    write_reference(ref, "scene-2", "scene_2", "Scene 2: large scale, long corridor",
                    "The paper's large-scale scene (53.3 m x 20 m) with a long corridor, from the reference code's scene2.png.", 24)
    write_scene3()
    write_pythonrobotics()
    write_corridor_ring()
    write_long_loop()
    print("wrote", sorted(p.name for p in (ROOT / "scenes").iterdir()))
