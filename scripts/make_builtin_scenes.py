"""Regenerate the built-in scene files under scenes/ (run once; the outputs are committed).

- scene_1, scene_2: the reference code's maps and control sequences
  (../shared/data/reference-scenes), at 0.1 m per pixel;
- scene_3: the paper's square medium-scale scene, which has no published map, designed here;
- pythonrobotics: the landmark demo of PythonRobotics' EKF-SLAM / FastSLAM examples.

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


if __name__ == "__main__":
    ref = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT.parent / "shared" / "data" / "reference-scenes"
    (ROOT / "scenes").mkdir(exist_ok=True)
    write_reference(ref, "scene-1", "scene_1", "Scene 1: small scale, distinct obstacles",
                    "The paper's small-scale scene (20 m x 10 m) with walls and distinct obstacles, from the reference code's scene1.png.", 16)
    write_reference(ref, "scene-2", "scene_2", "Scene 2: large scale, long corridor",
                    "The paper's large-scale scene (53.3 m x 20 m) with a long corridor, from the reference code's scene2.png.", 24)
    write_scene3()
    write_pythonrobotics()
    print("wrote", sorted(p.name for p in (ROOT / "scenes").iterdir()))
