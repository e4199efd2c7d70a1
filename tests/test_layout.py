"""The checkout's layout and what the wheel is built from: the packages pyproject.toml lists, the
top-level scenes/ mapped into the package, and a code version that does not depend on where the
scene files sit (a checkout's scenes/ or an install's bench/scenes/)."""
import shutil
import tomllib

from conftest import ROOT


def _setuptools():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_package_folder_is_listed_for_the_wheel():
    # the packages are listed by hand (a find would not see scenes/ as bench.scenes): a new
    # sub-package left out of the list would be missing from the wheel
    listed = set(_setuptools()["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("algorithms", "bench")
             for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts}
    assert found <= listed, f"not listed in pyproject.toml: {sorted(found - listed)}"
    assert listed - found == {"bench.scenes", "bench.suites", "bench.datasets"}  # the data-only packages


def test_the_top_level_scenes_folder_is_the_packaged_one():
    import bench

    st = _setuptools()
    assert st["package-dir"] == {"bench.scenes": "scenes", "bench.datasets": "datasets"}
    assert st["package-data"]["bench.datasets"] == ["registry.toml"]  # the public logs' registry ships too
    assert bench.SCENES == ROOT / "scenes" and bench.SUITES == ROOT / "bench" / "suites"
    names = {p.name for p in bench.SCENES.iterdir()}
    assert {"scene_1.toml", "scene_1.png", "scene_3.png", "pythonrobotics.toml"} <= names
    patterns = st["package-data"]["bench.scenes"]
    assert all(any(p.endswith(pat.lstrip("*")) for pat in patterns) for p in names)  # all of them ship
    assert not (ROOT / "bench" / "builtin").exists()


def test_code_version_names_scenes_the_same_from_any_folder(tmp_path, monkeypatch):
    import bench.run.plugins as plugins

    before = plugins.code_version()
    shutil.copytree(ROOT / "scenes", tmp_path / "scenes")
    monkeypatch.setattr(plugins, "SCENES", tmp_path / "scenes")  # as an installed copy sees them
    assert plugins.code_version() == before
    (tmp_path / "scenes" / "scene_1.toml").write_text((ROOT / "scenes" / "scene_1.toml").read_text() + "\n")
    assert plugins.code_version() != before  # a scene file is part of the code version


def test_the_committed_reports_install_is_pinned_in_the_constraints_file():
    """reports/constraints.txt pins the install the committed reports were made with: every
    library version a committed report's runs recorded is pinned there at that version."""
    import csv
    import re

    def norm(name):
        return re.sub(r"[-_.]+", "-", name).lower()

    pins = {}
    for line in (ROOT / "reports" / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[norm(name)] = version.strip()
    assert {"numpy", "numba", "gtsam", "scipy"} <= set(pins)
    seen = 0
    for name in ("paper", "real", "noise", "corridors"):  # the committed ones (CI renders reports/smoke too)
        results = ROOT / "reports" / name / "results.csv"
        with open(results, newline="") as f:
            envs = {row["environment"] for row in csv.DictReader(f) if row.get("environment")}
        for env in envs:
            for part in env.split("; "):
                name, _, version = part.partition(" ")
                if name == "python" or version == "-":
                    continue
                seen += 1
                assert pins.get(norm(name)) == version, (results.parent.name, name, version, pins.get(norm(name)))
    assert seen  # at least one committed report records its versions
