"""scripts/speed_vs_gmapping.py's GMapping side, against a stand-in for gfs_nogui that behaves as it
does: a filter thread that reads the log and writes FRAME records, a main thread that polls it
without sleeping, and much written to stderr. The script must separate the filter thread's work
from the polling, count the processed scans, and not stall on the stand-in's output."""
import importlib.util
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FAKE_GFS = textwrap.dedent("""\
    #!{python}
    import sys, threading, time
    args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
    assert args["-particles"] == "30"
    done = threading.Event()

    def filter_thread():
        with open(args["-filename"]) as log, open(args["-outfilename"], "w") as out:
            for line in log:
                x, t0 = 0, time.thread_time()
                while time.thread_time() - t0 < 0.15:  # an update's work: 0.15 s of this thread's CPU
                    x += 1
                out.write(f"FRAME {{x}}\\n")
                sys.stderr.write("scan matched " * 5000 + "\\n")  # 65 kB a scan: more than a pipe holds
        done.set()

    threading.Thread(target=filter_thread).start()
    while not done.is_set():  # gfs_nogui's main loop: it polls the thread's events, never sleeping
        pass
    """)


@pytest.fixture
def script():
    spec = importlib.util.spec_from_file_location("speed_vs_gmapping", ROOT / "scripts" / "speed_vs_gmapping.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads the threads' CPU from /proc")
def test_gmapping_own_work_leaves_out_the_polling_main_thread(script, tmp_path):
    gfs = tmp_path / "gfs_nogui"
    gfs.write_text(FAKE_GFS.format(python=sys.executable))
    gfs.chmod(0o755)
    log = tmp_path / "intel.log"
    log.write_text("FLASER 1\nFLASER 2\nFLASER 3\nFLASER 4\n")
    got = script.run_gmapping(str(gfs), "intel", str(log), [], tmp_path / "out")
    assert got["processed_scans"] == 4
    assert got["loading_cpu_s"] is not None  # the filter thread was seen starting
    assert got["filter_thread_cpu_s"] > 0
    # own work = set-up + filter thread, a part of the process's CPU, which the polling adds to
    assert got["own_cpu_s"] == pytest.approx(got["loading_cpu_s"] + got["filter_thread_cpu_s"])
    assert got["own_cpu_s"] <= got["cpu_s"] + 0.05


def test_without_a_binary_the_stored_figures_say_where_they_come_from(script):
    ref = script.reference_gmapping("intel")
    assert ref["own_cpu_s"] < ref["cpu_s"] and "back to back" in ref["source"] and "--gfs" in ref["source"]
    assert script.reference_gmapping("no-such-log") is None


def test_repeated_pairs_interleave_ours_and_gmappings_and_give_the_median(script, tmp_path, monkeypatch, capsys):
    calls = []
    cpu = iter([10.0, 12.0, 11.0])  # ours per pair; GMapping's own work is 40 s each time

    def ours(log, seed, out, params=()):
        calls.append(("ours", log, params))
        return {"cpu_s": next(cpu), "wall_s": 1.0, "update_cpu_s": 9.0, "processed_scans": 100,
                "rel_trans_mean": 0.03, "rel_rot_mean": 0.8}

    def gmapping(gfs, log, carmen, extra, out):
        calls.append(("gmapping", log, carmen))
        return {"cpu_s": 80.0, "own_cpu_s": 40.0, "wall_s": 40.0, "source": "measured now", "loading_cpu_s": 0.1,
                "filter_thread_cpu_s": 39.9, "processed_scans": 50}

    monkeypatch.setattr(script, "run_ours", ours)
    monkeypatch.setattr(script, "run_gmapping", gmapping)
    carmen = tmp_path / "intel.log"
    carmen.write_text("FLASER 1\n")
    out = tmp_path / "rows.json"
    assert script.main(["--gfs", "gfs_nogui", "--carmen", str(carmen), "--repeat", "3", "-p", "proposal_samples=5",
                        "--json", str(out)]) == 0
    assert [c[0] for c in calls] == ["ours", "gmapping"] * 3  # interleaved, not three of each
    assert all(c[2] == ("proposal_samples=5",) for c in calls if c[0] == "ours")
    assert all(c[2] == str(carmen) for c in calls if c[0] == "gmapping")
    import json

    rows = json.loads(out.read_text())
    assert [r["pair"] for r in rows] == [0, 1, 2]
    assert [r["ratio_own"] for r in rows] == [0.25, 0.3, 0.275]
    text = capsys.readouterr().out
    assert "median ratio to GMapping's own work over 3 pairs 0.28x" in text
    assert "fastslam[proposal_samples=5]" in text


def test_a_setting_without_a_value_is_refused(script):
    for bad in ("proposal_samples", "=5"):  # as slam -p refuses them
        with pytest.raises(SystemExit, match="KEY=VALUE"):
            script.main(["-p", bad])
