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
    from bench.data.scene import list_scenes, load_scene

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


# ----------------------------------------------------------------------------- issue 14: refused up front
def test_an_output_path_that_is_a_file_is_refused_before_any_work(tmp_path, capsys):
    blocker = tmp_path / "taken"
    blocker.write_text("a file, not a folder")
    one_line_error(capsys, "slam", "scene_1", "-e", "odometry", "--max-frames", "3", "-o", blocker,
                   match=[str(blocker), "is a file"])
    one_line_error(capsys, "run", "smoke", "-o", blocker, match=[str(blocker), "is a file"])
    one_line_error(capsys, "run", "smoke", "-o", tmp_path / "res", "--report", blocker, match=[str(blocker), "report folder"])
    assert not (tmp_path / "res" / "runs").exists()  # refused before a run was computed
    one_line_error(capsys, "export", "scene_1", "-o", blocker, match=[str(blocker), "is a file"])
    one_line_error(capsys, "report", ROOT / "reports" / "paper", "-o", blocker, match=[str(blocker), "is a file"])


@pytest.mark.parametrize("what", ["png", "folder"])
def test_a_picture_or_a_folder_where_a_dataset_or_suite_is_expected(tmp_path, capsys, what):
    if what == "png":
        bad = tmp_path / "picture.png"
        shutil.copy(ROOT / "scenes" / "scene_1.png", bad)
    else:
        bad = tmp_path / "a_folder"
        bad.mkdir()
    one_line_error(capsys, "info", bad, match=[str(bad)])
    one_line_error(capsys, "slam", bad, "-e", "odometry", "-o", tmp_path / "o", match=[str(bad)])
    one_line_error(capsys, "run", bad, "--no-report", match=[str(bad), "suite"])
    as_toml = tmp_path / ("binary.toml" if what == "png" else "folder.toml")
    if what == "png":
        shutil.copy(bad, as_toml)
    else:
        as_toml.mkdir()
    one_line_error(capsys, "info", as_toml, match=[str(as_toml)])
    one_line_error(capsys, "run", as_toml, "--no-report", match=[str(as_toml)])


def test_negative_jobs_and_counts_are_refused(tmp_path, capsys):
    one_line_error(capsys, "run", "smoke", "--jobs", "-2", "-o", tmp_path / "r", match=["--jobs -2"])
    for n in ("0", "-5"):
        one_line_error(capsys, "slam", "scene_1", "-e", "odometry", "--max-frames", n, "-o", tmp_path / "s",
                       match=[f"--max-frames {n}"])
        one_line_error(capsys, "run", "smoke", "--max-frames", n, "-o", tmp_path / "r", match=[f"--max-frames {n}"])
    one_line_error(capsys, "slam", "scene_1", "-e", "odometry", "--time-limit", "-1", "-o", tmp_path / "s",
                   match=["--time-limit -1"])
    one_line_error(capsys, "run", "smoke", "--seeds", "99", "-o", tmp_path / "r", match=["--seeds 99", "smoke"])
    assert not (tmp_path / "s" / "runs").exists() and not (tmp_path / "r" / "runs").exists()


@pytest.mark.parametrize("key, value", [("time_limit", "-1"), ("max_frames", "0"), ("max_frames", "-5")])
def test_suite_with_a_negative_limit_or_no_frames(tmp_path, capsys, key, value):
    p = tmp_path / "s.toml"
    p.write_text(f'name = "s"\n[[experiment]]\nname = "e"\nscenes = ["scene_1"]\nestimators = ["odometry"]\n{key} = {value}\n')
    one_line_error(capsys, "run", p, "-o", tmp_path / "r", match=[str(p), f"experiment[0].{key}"])


@pytest.mark.parametrize("args, match", [
    (["-e", "fastslam", "-p", "optimiser=nope"], ["nope"]),
    (["-e", "fastslam-pso", "-p", "optimiser.bogus=1"], ["bogus"]),
    (["-e", "fastslam", "--sensor", "no-such-sensor"], ["no-such-sensor"]),
    (["-e", "fastslam", "--noise", "purple:2"], ["purple"]),
    (["-e", "fastslam", "-p", "particles=0"], ["particles"]),
])
def test_slam_with_a_bad_configuration_writes_nothing(tmp_path, capsys, args, match):
    out = tmp_path / "o"
    one_line_error(capsys, "slam", "scene_1", *args, "--max-frames", "3", "-o", out, match=match)
    assert not out.exists() or not any(out.rglob("record.json"))


def test_a_zero_quaternion_in_a_tum_file_is_refused(tmp_path, capsys):
    ref = tmp_path / "ref.tum"
    ref.write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n")
    bad = tmp_path / "est.tum"
    bad.write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 0\n2 2 0 0 0 0 0 1\n")
    one_line_error(capsys, "evaluate", ref, bad, match=[f"{bad}:2", "quaternion"])
    scaled = tmp_path / "scaled.tum"  # a quaternion is a rotation up to its scale, as in evo
    scaled.write_text("0 0 0 0 0 0 0 2\n1 1 0 0 0 0 0 2\n2 2 0 0 0 0 0 2\n")
    rc, out, err = run_cli(capsys, "evaluate", ref, scaled, "--json")
    assert rc == 0 and abs(__import__("json").loads(out)["rpe_rotation"]["max"]) < 1e-9


@pytest.mark.parametrize("drop", ["lidar", "angles"])
def test_a_dataset_file_with_ranges_but_no_lidar_geometry(tmp_path, capsys, drop):
    from bench.data.simulate import dataset_for

    good = tmp_path / "good.npz"
    dataset_for("scene_1", seed=0, sensor="sparse").save(good)
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != drop}
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    one_line_error(capsys, "info", bad, match=[str(bad), drop, "missing array"])
    out = tmp_path / "o"  # slam opens the dataset before the run: one line, exit 2, no failed record, no folder
    one_line_error(capsys, "slam", bad, "-e", "fastslam", "-o", out, match=[str(bad), drop, "missing array"])
    assert not out.exists()


def test_an_output_folder_below_a_file_is_refused_and_nothing_is_created(tmp_path, capsys):
    blocker = tmp_path / "taken"
    blocker.write_text("a file")
    one_line_error(capsys, "slam", "scene_1", "-e", "odometry", "--max-frames", "3", "-o", blocker / "sub" / "dir",
                   match=[str(blocker), "cannot be made"])
    fresh = tmp_path / "not" / "yet"
    one_line_error(capsys, "slam", tmp_path / "missing.npz", "-e", "odometry", "-o", fresh, match=["missing.npz"])
    assert not (tmp_path / "not").exists()  # the check made no folder for a run that was refused


def test_a_suite_naming_a_missing_log_or_a_folder(tmp_path, capsys):
    (tmp_path / "a_folder").mkdir()
    for ref in ("no_such.log.gz", "a_folder"):
        p = tmp_path / "s.toml"
        p.write_text(f'name = "s"\n[[experiment]]\nname = "e"\nlogs = ["{ref}"]\nestimators = ["odometry"]\n')
        one_line_error(capsys, "run", p, "-o", tmp_path / "r", match=[str(p), "experiment[0].logs", ref])


@pytest.mark.parametrize("extra, match", [
    (["--ref-map", "ref.yaml"], ["--ref-map and --est-map", "give both"]),
    (["--delta", "0.5"], ["--delta 0.5", "whole number of frames"]),
    (["--delta", "0"], ["--delta 0", "whole number of frames"]),
    (["--delta", "-1", "--delta-unit", "m"], ["--delta -1", "metres > 0"]),
    (["--max-diff", "-0.1"], ["--max-diff -0.1", "seconds >= 0"]),
])
def test_evaluate_refuses_options_that_would_mislead_in_one_line(tmp_path, capsys, extra, match):
    ref = tmp_path / "ref.tum"
    ref.write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n")
    one_line_error(capsys, "evaluate", ref, ref, *extra, match=match)
    rc, out, _ = run_cli(capsys, "evaluate", ref, ref, "--delta", "2", "--json")  # a whole number given as 2
    assert rc == 0 and __import__("json").loads(out)["rpe_translation"]["delta"] == 2
