"""scripts/perturbation_spread.py: a run repeated under settings changes, and the spread of its error."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_each_perturbation_is_one_run_with_its_setting_and_the_spread_is_of_their_errors():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "perturbation_spread.py"), "scene_1", "-e", "fastslam",
                        "--max-frames", "40", "--vary", "match_levels=2", "--vary", "match_levels=4", "--json"],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["metric"] == "ate_rmse" and s["runs"] == 3
    assert [row["perturbation"] for row in s["rows"]] == ["(none)", "match_levels=2", "match_levels=4"]
    errs = [row["error"] for row in s["rows"]]
    assert errs[2] == errs[0]  # the default is 4 levels: the same run, seeded alike
    assert errs[1] != errs[0]  # two levels match otherwise: the setting reached the run
    assert s["min"] == min(errs) and s["max"] == max(errs) and s["min"] <= s["median"] <= s["max"]
