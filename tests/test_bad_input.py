"""Bad input gets one line on stderr naming the file and the field, exit status 2, no traceback."""
import shutil

import numpy as np
import pytest

from conftest import ROOT, run_cli

GOOD = """title = "t"
image = "m.png"
resolution = 0.1
start = [1.0, 1.0, 0.0]
[route]
controls = [[0.1, 0.0], [0.1, 0.0]]
"""


def make_scene(tmp_path, text=GOOD, image=True):
    if image:
        from PIL import Image

        a = np.full((30, 40), 255, dtype=np.uint8)
        a[0, :] = a[-1, :] = 0
        a[:, 0] = a[:, -1] = 0
        a[10:20, 20:22] = 0
        Image.fromarray(a).save(tmp_path / "m.png")
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def one_line_error(capsys, *argv, match):
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for m in match:
        assert m in lines[0], lines[0]
    return lines[0]


def test_good_scene_loads(tmp_path, capsys):
    p = make_scene(tmp_path)
    rc, out, err = run_cli(capsys, "info", p)
    assert rc == 0 and "frames" in out


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda s: s.replace('image = "m.png"', 'image = "missing.png"'), "image"),
        (lambda s: s.replace("resolution = 0.1", "resolution = 0.1\ncolour = 3"), "colour"),
        (lambda s: s.replace("resolution = 0.1", "resolution = -0.1"), "resolution"),
        (lambda s: s.replace("start = [1.0, 1.0, 0.0]", "start = [2.05, 1.5, 0.0]"), "start"),
        (lambda s: s.replace("[[0.1, 0.0], [0.1, 0.0]]", "[[0.1, 90.0]" + ", [0.5, 0.0]" * 10 + "]"), "route"),
        (lambda s: s.replace("[route]", "[route]\nspeed_kmh = 3"), "route.speed_kmh"),
        (lambda s: s.replace("controls = [[0.1, 0.0], [0.1, 0.0]]", "controls = [[0.1]]"), "route.controls[0]"),
        (lambda s: s.replace("start = [1.0, 1.0, 0.0]", "start = [1.0, 1.0]"), "start"),
    ],
)
def test_malformed_scene(tmp_path, capsys, edit, field):
    p = make_scene(tmp_path, edit(GOOD))
    line = one_line_error(capsys, "simulate", p, "-o", tmp_path / "o.npz", match=[str(p), field])
    assert not (tmp_path / "o.npz").exists(), line


def test_start_inside_wall_and_route_leaving_map_messages(tmp_path, capsys):
    p = make_scene(tmp_path, GOOD.replace("start = [1.0, 1.0, 0.0]", "start = [2.05, 1.5, 0.0]"))
    one_line_error(capsys, "info", p, match=["start", "inside an obstacle"])
    p = make_scene(tmp_path, GOOD.replace("[[0.1, 0.0], [0.1, 0.0]]", "[[0.1, -90.0]" + ", [0.5, 0.0]" * 10 + "]"))
    one_line_error(capsys, "info", p, match=["route", "leaves the map"])


def test_unknown_scene_and_sensor(tmp_path, capsys):
    one_line_error(capsys, "simulate", "no_such_scene", match=["no_such_scene"])
    one_line_error(capsys, "simulate", "scene_1", "--sensor", "laser9000", "-o", tmp_path / "x.npz", match=["laser9000"])
    one_line_error(capsys, "simulate", "scene_1", "--noise", "pink", "-o", tmp_path / "x.npz", match=["pink"])


def test_carmen_line_with_wrong_field_count(tmp_path, capsys):
    p = tmp_path / "bad.log"
    p.write_text("ODOM 0 0 0 0 0 0 1.0 h 1.0\nFLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 2.0 h\n")
    one_line_error(capsys, "info", p, match=["bad.log:2", "FLASER", "expected 14 fields"])


def test_truncated_dataset_file(tmp_path, capsys):
    rc, _, _ = run_cli(capsys, "simulate", "scene_1", "-o", tmp_path / "d.npz")
    assert rc == 0
    data = (tmp_path / "d.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 3])
    one_line_error(capsys, "info", tmp_path / "cut.npz", match=["cut.npz", "truncated"])


def test_builtin_scenes_all_load():
    from bench.scene import list_scenes, load_scene

    names = list_scenes()
    assert {"scene_1", "scene_2", "scene_3", "pythonrobotics"} <= set(names)
    for n in ("scene_1", "scene_2", "scene_3"):
        s = load_scene(n)
        assert 10 <= len(s.landmarks) <= 30
    assert len(load_scene("pythonrobotics").landmarks) == 8


def test_scene_path_works_like_a_name(tmp_path, capsys):
    shutil.copy(ROOT / "scenes" / "scene_1.toml", tmp_path / "mine.toml")
    shutil.copy(ROOT / "scenes" / "scene_1.png", tmp_path / "scene_1.png")
    rc, out, _ = run_cli(capsys, "info", tmp_path / "mine.toml", "--json")
    assert rc == 0 and '"frames": 279' in out


def test_scenes_listing_and_plot(tmp_path, capsys):
    rc, out, _ = run_cli(capsys, "scenes", "--json")
    import json

    rows = json.loads(out)
    assert {r["name"] for r in rows} >= {"scene_1", "scene_2", "scene_3"}
    s2 = next(r for r in rows if r["name"] == "scene_2")
    assert s2["steps"] == 667 and s2["width_m"] == pytest.approx(53.3)
    rc, out, _ = run_cli(capsys, "plot-scenes", "-o", tmp_path / "f1.png")
    assert rc == 0 and (tmp_path / "f1.png").stat().st_size > 10000
