"""The fuzz rule in CI: a short budget of mutated inputs per format family (seconds), and a
hypothesis search over special-value tokens in real CARMEN lines. The long campaign (10 000 inputs
per family) is ``python scripts/fuzz.py`` or ``pytest -m fuzz tests/fuzz`` (docs/robustness.md)."""
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fuzzing  # noqa: E402

CI_INPUTS = 8  # per family: a few seconds in all


@pytest.fixture(scope="module")
def families(tmp_path_factory):
    if not (fuzzing.REAL / "aces.bag").exists():
        pytest.skip(f"shared data not found at {fuzzing.REAL}")
    return fuzzing.build_seeds(tmp_path_factory.mktemp("fuzz-seeds"))


def test_every_format_family_is_fuzzed(families):
    assert set(families) == {"carmen", "carmen-gz", "relations", "tum", "scene", "suite", "map", "npz", "rosbag1",
                             "rosbag2-sqlite3", "rosbag2-mcap"}


def test_seeds_read_unmutated(families, tmp_path):
    """A seed that did not read would make every mutant a refusal and the fuzzing worthless."""
    for name, fam in families.items():
        for k, seed in enumerate(fam.seeds):
            folder = tmp_path / name / str(k)
            fuzzing.write_input(folder, seed.files)
            assert fuzzing.classify(fam, folder / seed.target) == ("read", ""), (name, k)


def test_the_oracle_catches_what_breaks_the_rule(families, tmp_path):
    """The classifier itself: a traceback, a read of an unbounded map and a two-line refusal are
    findings (so the short campaign below can fail)."""
    from bench.errors import DatasetError

    def boom(p):
        raise IndexError("list index out of range")

    def two_lines(p):
        raise DatasetError(f"{p}: first\nsecond")

    fam = families["carmen"]
    folder = tmp_path / "x"
    fuzzing.write_input(folder, fam.seeds[0].files)
    target = folder / fam.seeds[0].target
    assert fuzzing.classify(fuzzing.Family("t", "", [], boom, fam.check), target)[0] == "crash"
    assert fuzzing.classify(fuzzing.Family("t", "", [], two_lines, fam.check), target)[0] == "bad-refusal"
    ds = fam.open(target)
    ds.map_spec = type(ds.map_spec)(0.05, (0.0, 0.0), (20_000, 20_000))
    assert fam.check(ds) != ""


def test_short_campaign_every_family(families, tmp_path):
    tallies = fuzzing.campaign(families, list(families), CI_INPUTS, seed=int(os.environ.get("FUZZ_SEED", 0)),
                               timeout=120.0, work=tmp_path)
    findings = {n: t.findings for n, t in tallies.items() if t.findings}
    assert not findings, findings
    assert all(t.inputs == CI_INPUTS for t in tallies.values())


@pytest.mark.fuzz
def test_long_campaign(families, tmp_path):
    """``pytest -m fuzz tests/fuzz``: FUZZ_INPUTS (default 10 000) inputs per family."""
    n = int(os.environ.get("FUZZ_INPUTS", 10_000))
    tallies = fuzzing.campaign(families, list(families), n, seed=int(os.environ.get("FUZZ_SEED", 0)), work=tmp_path)
    print(fuzzing.summary_table(tallies))
    findings = {name: t.findings[:10] for name, t in tallies.items() if t.findings}
    assert not findings, findings


_LOG = None


def _carmen_lines():
    global _LOG
    if _LOG is None:
        _LOG = fuzzing._excerpt_carmen(fuzzing.REAL / "intel.raw.log.gz", 6).splitlines(keepends=True)
    return _LOG


@pytest.mark.skipif(not (fuzzing.REAL / "intel.raw.log.gz").exists(), reason="shared data not found")
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(line=st.integers(0, 10_000), token=st.integers(0, 10_000),
       value=st.one_of(st.sampled_from(fuzzing.SPECIALS), st.text(max_size=6),
                       st.floats(allow_nan=True, allow_infinity=True).map(repr)))
def test_special_tokens_in_real_carmen_lines(tmp_path, line, token, value):
    from bench.data.sources import open_dataset

    lines = _carmen_lines()
    i = line % len(lines)
    tok = lines[i].split(b" ")
    tok[token % len(tok)] = value.encode("utf-8", "surrogatepass")
    data = b"".join(lines[:i]) + b" ".join(tok) + b"".join(lines[i + 1:])
    p = tmp_path / "hyp.log"
    p.write_bytes(data)
    fam = fuzzing.Family("carmen", "", [], lambda q: open_dataset(q, relations=None), fuzzing.check_dataset)
    outcome, detail = fuzzing.classify(fam, p)
    assert outcome in ("read", "refused"), (value, detail)
