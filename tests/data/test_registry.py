"""The dataset registry: the public logs by name, fetched from a real local HTTP server (a mirror
of the source's layout), verified by sha256, cached, resumed, refused."""
import hashlib
import json
import os
import tomllib
from pathlib import Path

import pytest

from bench.data import registry as R
from bench.errors import DataUnavailable

from conftest import run_cli

pytest.importorskip("pytest_httpserver")


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    """A registry of one small log whose files the test makes, a fresh cache, no mirror."""
    bag = os.urandom(300_000)
    rel = b"0 1 0.1 0 0 0 0 0\n"
    reg = tmp_path / "registry.toml"
    reg.write_text(f'''base_url = "http://127.0.0.1:9/src/"
[logs.tiny]
title = "a test log"
bag = {{ path = "bag/tiny.orig.bag", size = {len(bag)}, sha256 = "{_sha(bag)}" }}
relations_file = {{ path = "data/tiny.relations", size = {len(rel)}, sha256 = "{_sha(rel)}" }}
''')
    monkeypatch.setattr(R, "registry_file", lambda: reg)
    R._CACHE.clear()
    monkeypatch.setenv("FASTSLAM_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("FASTSLAM_BENCH_DATA", raising=False)
    yield {"bag": bag, "rel": rel, "cache": tmp_path / "cache" / "logs" / "tiny"}
    R._CACHE.clear()


def _serve(httpserver, files: dict):
    for path, data in files.items():
        httpserver.expect_request("/" + path).respond_with_data(data)
    return httpserver.url_for("/")


def test_the_registry_lists_the_standard_logs_with_valid_entries():
    reg = R.load_registry()
    assert list(reg.logs) == ["intel", "aces", "fr079", "mit-csail", "fr-clinic"]
    assert reg.base_url.startswith("https://") and "52bfaa91c8e5e56f119265d409b1692ca29d48d2" in reg.base_url
    for e in reg.logs.values():
        assert e.bag.path.startswith("bag/") and e.bag.path.endswith(".orig.bag")
        assert e.relations_file.path == f"data/{e.name}.relations"
        assert e.scans and e.size > 0


def test_a_malformed_registry_entry_is_one_line_naming_the_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('base_url = "x"\n[logs.a]\ntitle = "t"\nbag = { path = "b", size = 1, sha256 = "zz" }\n'
                 'relations_file = { path = "r", size = 1, sha256 = "zz" }\n')
    with pytest.raises(Exception) as e:
        R.load_registry(p)
    assert "logs.a.bag.sha256" in str(e.value) and "\n" not in str(e.value)


def test_the_shared_copies_match_the_registry_hashes(shared_data):
    reg = R.load_registry()
    for name in ("intel", "aces"):
        e = reg.logs[name]
        assert R.sha256(shared_data / "real" / f"{name}.bag") == e.bag.sha256
        assert R.sha256(shared_data / "real" / f"{name}.relations") == e.relations_file.sha256
        assert (shared_data / "real" / f"{name}.bag").stat().st_size == e.bag.size


def test_fetch_from_an_http_mirror_verifies_and_caches(tiny, httpserver, monkeypatch):
    url = _serve(httpserver, {"bag/tiny.orig.bag": tiny["bag"], "data/tiny.relations": tiny["rel"]})
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", url)
    files = R.fetch("tiny", progress=False)
    assert files["bag"].read_bytes() == tiny["bag"] and files["bag"].parent == tiny["cache"]
    assert files["relations_file"].read_bytes() == tiny["rel"]
    assert R.cached(R.get("tiny"))
    assert not list(tiny["cache"].glob("*.part"))


def test_a_cached_log_is_used_without_the_network(tiny, httpserver, monkeypatch):
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", _serve(httpserver, {"bag/tiny.orig.bag": tiny["bag"],
                                                                  "data/tiny.relations": tiny["rel"]}))
    R.fetch("tiny", progress=False)
    n = len(httpserver.log)
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", "http://127.0.0.1:9/")  # nothing listens there
    files = R.fetch("tiny", progress=False)
    assert files["bag"].read_bytes() == tiny["bag"] and len(httpserver.log) == n
    assert R.fetch.last_sources == {"bag": "cache", "relations_file": "cache"}


def test_a_hash_mismatch_is_refused_and_nothing_is_kept(tiny, httpserver, monkeypatch):
    bad = bytearray(tiny["bag"])
    bad[1000] ^= 0xFF
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", _serve(httpserver, {"bag/tiny.orig.bag": bytes(bad),
                                                                  "data/tiny.relations": tiny["rel"]}))
    with pytest.raises(DataUnavailable) as e:
        R.fetch("tiny", progress=False)
    assert "does not match" in str(e.value) and "nothing kept" in str(e.value) and "\n" not in str(e.value)
    assert not any(p.is_file() and not p.name.endswith(".sha256") for p in tiny["cache"].rglob("*"))


def test_a_damaged_cached_file_is_never_used(tiny, httpserver, monkeypatch):
    tiny["cache"].mkdir(parents=True)
    (tiny["cache"] / "tiny.orig.bag").write_bytes(tiny["bag"][:-1] + b"\0")  # the right size, the wrong bytes
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", _serve(httpserver, {"bag/tiny.orig.bag": tiny["bag"],
                                                                  "data/tiny.relations": tiny["rel"]}))
    files = R.fetch("tiny", progress=False)
    assert files["bag"].read_bytes() == tiny["bag"]


def test_an_interrupted_download_is_not_used_and_resumes_where_it_stopped(tiny, httpserver, monkeypatch):
    from werkzeug.wrappers import Response

    bag = tiny["bag"]
    cut = 120_000
    ranges = []

    def cut_off(request):  # announces the whole file, sends a part, then drops the connection
        def body():
            yield bag[:cut]
            raise ConnectionError("dropped")
        return Response(body(), headers={"Content-Length": str(len(bag))})

    httpserver.expect_ordered_request("/bag/tiny.orig.bag").respond_with_handler(cut_off)
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", httpserver.url_for("/"))
    with pytest.raises(DataUnavailable) as e:
        R.fetch("tiny", progress=False)
    assert "the next fetch resumes" in str(e.value)
    assert not (tiny["cache"] / "tiny.orig.bag").exists()
    part = tiny["cache"] / "tiny.orig.bag.part"
    assert 0 < part.stat().st_size <= cut

    def ranged(request):
        rng = request.headers.get("Range")
        ranges.append(rng)
        start = int(rng.split("=")[1].split("-")[0])
        return Response(bag[start:], status=206, headers={"Content-Range": f"bytes {start}-{len(bag) - 1}/{len(bag)}"})

    kept = part.stat().st_size
    httpserver.clear()
    httpserver.expect_request("/bag/tiny.orig.bag").respond_with_handler(ranged)
    httpserver.expect_request("/data/tiny.relations").respond_with_data(tiny["rel"])
    files = R.fetch("tiny", progress=False)
    assert ranges == [f"bytes={kept}-"]  # only the rest was asked for
    assert files["bag"].read_bytes() == bag and not part.exists()


def test_offline_with_no_mirror_is_one_line_saying_what_to_do(tiny):
    with pytest.raises(DataUnavailable) as e:
        R.fetch("tiny", progress=False)
    msg = str(e.value)
    assert "\n" not in msg and "FASTSLAM_BENCH_DATA" in msg and "tiny" in msg and "cannot download" in msg


def test_a_folder_mirror_is_copied_and_checked(tiny, tmp_path, monkeypatch):
    m = tmp_path / "mirror"
    (m / "bag").mkdir(parents=True)
    (m / "data").mkdir()
    (m / "bag" / "tiny.orig.bag").write_bytes(tiny["bag"])
    (m / "data" / "tiny.relations").write_bytes(tiny["rel"])
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", str(m))
    assert R.fetch("tiny", progress=False)["bag"].read_bytes() == tiny["bag"]
    (m / "data" / "tiny.relations").unlink()
    monkeypatch.setenv("FASTSLAM_BENCH_CACHE", str(tmp_path / "other"))
    with pytest.raises(DataUnavailable, match="has no data/tiny.relations"):
        R.fetch("tiny", progress=False)


def test_data_list_and_fetch_commands(tiny, httpserver, monkeypatch, capsys):
    rc, out, _ = run_cli(capsys, "data", "list", "--json")
    rows = json.loads(out)
    assert rc == 0 and rows["logs"][0]["name"] == "tiny" and rows["logs"][0]["cached"] is False
    assert rows["cache"] == str(tiny["cache"].parent)
    rc, _, err = run_cli(capsys, "data", "fetch", "--all", "--quiet")
    assert rc == 2 and "not fetched: tiny" in err
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", _serve(httpserver, {"bag/tiny.orig.bag": tiny["bag"],
                                                                  "data/tiny.relations": tiny["rel"]}))
    rc, out, _ = run_cli(capsys, "data", "fetch", "tiny", "--quiet")
    assert rc == 0 and "bag/tiny.orig.bag: 300000 bytes, sha256" in out and "verified" in out
    rc, out, _ = run_cli(capsys, "data", "list")
    assert rc == 0 and "yes" in out
    rc, _, err = run_cli(capsys, "data", "fetch", "nope")
    assert rc == 2 and "unknown log 'nope'" in err


@pytest.fixture
def aces_mirror(shared_data, tmp_path, monkeypatch):
    """A fresh cache and a real local HTTP server serving the ACES bag and relations at the
    source's relative paths."""
    from pytest_httpserver import HTTPServer

    server = HTTPServer(host="127.0.0.1", port=0)
    server.start()
    server.expect_request("/bag/aces.orig.bag").respond_with_data((shared_data / "real" / "aces.bag").read_bytes())
    server.expect_request("/data/aces.relations").respond_with_data((shared_data / "real" / "aces.relations").read_bytes())
    R._CACHE.clear()
    monkeypatch.setenv("FASTSLAM_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("FASTSLAM_BENCH_DATA", server.url_for("/"))
    yield server
    server.clear()
    server.stop()


def test_a_log_name_works_wherever_a_dataset_does(aces_mirror, capsys):
    from bench.data.sources import dataset_kind, open_dataset

    assert dataset_kind("aces") == "log"
    ds = open_dataset("aces", max_frames=50)
    _, err = capsys.readouterr()
    assert "fetching log aces" in err
    assert ds.name == "aces" and ds.meta["source"] == "rosbag" and len(ds) == 50
    full = open_dataset("aces")
    assert len(full) == 7374 and len(full.relations) == 1279
    rc, out, _ = run_cli(capsys, "info", "aces", "--json")
    s = json.loads(out)
    assert rc == 0 and s["scans"] == 7374 and s["relations"] == 1279 and s["beams"] == 180


def test_a_parsed_log_is_kept_and_read_back_the_same_until_something_it_depends_on_changes(aces_mirror, monkeypatch):
    import numpy as np

    from bench.data import rosbag
    from bench.data.sources import open_dataset

    first = open_dataset("aces")
    kept = sorted((R.cache_root() / "aces").glob("parsed-*.pkl"))
    assert len(kept) == 1
    calls = []
    real = rosbag.read_rosbag
    monkeypatch.setattr(rosbag, "read_rosbag", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = open_dataset("aces")
    assert calls == []  # the bag was not read again
    assert np.array_equal(first.ranges, again.ranges) and np.array_equal(first.odom, again.odom)
    assert np.array_equal(first.relations, again.relations) and first.meta == again.meta
    assert again.setup().lidar.angles.tolist() == first.setup().lidar.angles.tolist()
    # other reader options are another file; a damaged file is read from the bag again and replaced
    open_dataset("aces", resolution=0.1)
    assert len(calls) == 1 and len(list((R.cache_root() / "aces").glob("parsed-*.pkl"))) == 2
    kept[0].write_bytes(b"not a pickle")
    third = open_dataset("aces")
    assert len(calls) == 2 and np.array_equal(third.ranges, first.ranges)
    open_dataset("aces")
    assert len(calls) == 2


def test_a_suite_skips_a_log_it_cannot_get_and_runs_it_once_it_can(aces_mirror, tmp_path, capsys, monkeypatch):
    suite = tmp_path / "s.toml"
    suite.write_text('name = "s"\nseeds = [0]\n[[experiment]]\nname = "e"\nlogs = ["aces", "fr079"]\n'
                     'estimators = ["odometry"]\nmax_frames = 30\n')
    out = tmp_path / "res"
    rc, _, err = run_cli(capsys, "run", str(suite), "-o", out, "--jobs", "1")
    assert rc == 0
    assert "2/2 runs" in err  # the progress bar counts the skipped run in its total, as it counts it done
    last = err.strip().splitlines()[-1]
    assert last.startswith("skipped 1 log not available here") and "fr079" in last and "data fetch fr079" in last
    from bench.run import load_results

    df = load_results(out)
    assert set(df["status"]) == {"ok", "skipped"}
    row = df[df["dataset"] == "fr079"].iloc[0]
    assert row["status"] == "skipped" and row["error"].startswith("log not available: fr079:")
    report = (out / "report" / "README.md").read_text()
    assert "all 1 runs" in report and "fastslam-bench data fetch fr079" in report
    # the next run tries the missing log again (it is not counted as done), the finished one is kept
    bag = os.urandom(10)
    aces_mirror.expect_request("/bag/fr079.orig.bag").respond_with_data(bag)
    rc, _, err = run_cli(capsys, "run", str(suite), "-o", out, "--jobs", "1", "--quiet", "--no-report")
    assert rc == 0 and "1 already done" in err and "does not match" in err.strip().splitlines()[-1]
