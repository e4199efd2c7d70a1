"""scripts/match_evaluations.py: the matcher's likelihood evaluations, counted on a replay that must
equal the compiled matcher."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _counts(*extra):
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "match_evaluations.py"), "scene_1", "--sensor", "lidar-2d",
                        "--start", "5", "--updates", "2", "-p", "particles=4", "--json", *extra],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_the_counts_are_of_the_replayed_updates_levels_and_models():
    s = _counts()
    assert s["updates"] == 2 and s["particle_updates"] == 8 and s["replay_mismatches"] == 0
    models = s["by_model"]
    assert abs(sum(m["evaluations"] for m in models) - s["evaluations_per_particle_update"]) < 1e-9
    # the coarse levels score every third of the likelihood's beams, the last one all of them
    beams = sorted({m["beams"] for m in models})
    assert len(beams) == 2 and beams[0] == -(-beams[1] // 3)
    assert 0 < s["stopped_by_bound"] < 1  # a precise sensor's climbs ask only whether a neighbour wins
    assert [c["step_xy"] for c in s["climbs"]] == [0.1, 0.05, 0.025, 0.0125]  # four levels, steps halved
    assert all(c["climbs"] == 8 for c in s["climbs"])
    assert s["distinct_cells_per_particle_update"] > 0 and s["beams_per_distinct_cell"] >= 1


def test_a_setting_reaches_the_counted_matcher():
    s = _counts("-p", "match_levels=2")
    assert [c["step_xy"] for c in s["climbs"]] == [0.1, 0.05]


def test_a_bad_dataset_or_setting_is_one_line_naming_it():
    for args in (["no_such_scene"], ["scene_1", "-p", "no_such_setting=1"]):
        r = subprocess.run([sys.executable, str(ROOT / "scripts" / "match_evaluations.py"), *args],
                           capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert r.returncode == 2 and r.stdout == ""
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and args[-1].split("=")[0] in lines[0]
