"""The README and the documentation say what the software does: their commands parse with the real
parser (the quick ones run), the CLI reference covers every option, the site's pages exist, and no
user-facing file speaks of the project's development (issue numbers)."""
from __future__ import annotations

import argparse
import importlib.util
import re
import shlex
from pathlib import Path

import pytest

from bench.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

# The exact set-up commands the README must show first, as CI runs them.
TESTS_COMMAND = 'python3 -m venv .venv-test && . .venv-test/bin/activate && pip install -e ".[test]" && python -m pytest'
MAIN_JOB = 'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && fastslam-bench run'

# Subcommands the README documents that land with other work; a README line that uses one is an
# expected failure until its parser is merged. strict: once the subcommand parses, this test fails
# and says to remove it from the set. (`data`: the registry of public logs by name.)
PENDING_SUBCOMMANDS: set = set()

# README commands quick enough to run in the test suite.
QUICK_SUBCOMMANDS = {"scenes", "sensors", "estimators"}


def _fenced_commands(text: str) -> list[str]:
    """Every `fastslam-bench ...` line of the bash blocks, continuation lines joined, comments dropped."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        block = block.replace("\\\n", " ")
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()
            if line.startswith("fastslam-bench"):
                out.append(line)
    return out


def _inline_commands(text: str) -> list[str]:
    """Every inline code span that is a `fastslam-bench ...` command without placeholders."""
    spans = re.findall(r"`(fastslam-bench [^`]+)`", text)
    return [s for s in spans if not re.search(r"[A-Z]{3,}|\.\.\.|\[|\|", s)]


def _readme_commands() -> list[str]:
    text = README.read_text(encoding="utf-8")
    seen, out = set(), []
    for c in _fenced_commands(text) + _inline_commands(text):
        if c not in seen:
            seen.add(c)
            out.append(c)
    return out


def _params():
    for cmd in _readme_commands():
        sub = shlex.split(cmd)[1] if len(shlex.split(cmd)) > 1 else ""
        marks = [pytest.mark.xfail(strict=True, reason=f"`{sub}` lands with other work")] if sub in PENDING_SUBCOMMANDS else []
        yield pytest.param(cmd, marks=marks, id=cmd[len("fastslam-bench "):][:60])


def test_the_readme_shows_the_two_set_up_commands_first_and_is_short():
    text = README.read_text(encoding="utf-8")
    assert TESTS_COMMAND in text and MAIN_JOB in text
    first_block = re.search(r"```bash\n(.*?)```", text, flags=re.S).group(1)
    assert TESTS_COMMAND in first_block and MAIN_JOB in first_block, "the set-up commands must be the README's first commands"
    assert len(text.splitlines()) <= 160
    assert "python -m pytest" in (ROOT / ".ci" / "run").read_text()


def test_the_readme_has_the_quickstart_commands():
    cmds = _readme_commands()
    assert len(cmds) >= 5
    for sub in ("run", "slam", "report"):
        assert any(shlex.split(c)[1] == sub for c in cmds), sub
    assert any("--plugin examples/" in c for c in cmds)


@pytest.mark.parametrize("command", list(_params()))
def test_each_readme_command_parses_with_the_real_parser(command):
    argv = shlex.split(command)[1:]
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help exits 0; a bad command exits 2
        assert e.code == 0, f"the README's `{command}` does not parse"
        return
    for p in getattr(args, "plugin", None) or []:
        assert (ROOT / p).is_file(), f"`{command}` names a plugin file that is not in the repository"


@pytest.mark.parametrize("command", [c for c in _readme_commands() if shlex.split(c)[1:2] and shlex.split(c)[1] in QUICK_SUBCOMMANDS])
def test_the_quick_readme_commands_run(command, capsys):
    assert main(shlex.split(command)[1:]) == 0
    assert capsys.readouterr().out.strip()


def test_the_readme_links_point_at_files_that_exist():
    text = README.read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        assert (ROOT / target).exists(), f"README links to {target}, which is not in the repository"


# ----------------------------------------------------------------------------- the site
def _site_hooks():
    spec = importlib.util.spec_from_file_location("docs_site_hooks", ROOT / "docs" / "hooks" / "site.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_cli_reference_is_the_parser():
    hooks = _site_hooks()
    parser = build_parser()
    page = hooks.cli_reference(parser)
    assert hooks.MARKER in (ROOT / "docs" / "cli.md").read_text()
    subs = hooks.subcommands(parser)
    assert {"slam", "run", "report", "scenes", "evaluate"} <= set(subs)
    for name, sp in subs.items():
        assert f"## `{name}`" in page
        for action in sp._actions:
            for opt in ([] if isinstance(action, argparse._HelpAction) else action.option_strings):
                assert f"`{opt}`" in page, f"{name} {opt} is missing from the CLI reference"


def test_every_page_in_the_nav_exists():
    yaml = pytest.importorskip("yaml")
    cfg = yaml.safe_load((ROOT / "mkdocs.yml").read_text())

    def pages(nav):
        for item in nav:
            for v in (item.values() if isinstance(item, dict) else [item]):
                if isinstance(v, list):
                    yield from pages(v)
                else:
                    yield v

    for page in pages(cfg["nav"]):
        assert (ROOT / "docs" / page).is_file() or (ROOT / page).is_file(), page
    for snippet in re.findall(r'--8<-- "([^"]+)"', "".join(p.read_text() for p in (ROOT / "docs").glob("*.md"))):
        assert (ROOT / snippet).is_file(), snippet


def test_the_one_file_estimator_example_runs(tmp_path, capsys):
    rc = main(["slam", "scene_1", "-e", "scaled-odometry", "-p", "scale=1.02", "--plugin",
               str(ROOT / "examples" / "scaled_odometry.py"), "--max-frames", "10", "-o", str(tmp_path)])
    assert rc == 0
    assert "ATE RMSE" in capsys.readouterr().out


# ----------------------------------------------------------------------------- the wording
USER_FACING = ["README.md", "CHANGELOG.md", "CONTRIBUTING.md", "docs", "reports", "bench", "algorithms",
               "datasets", "scenes", "examples"]
ISSUE_REF = re.compile(r"\b(?:issues?|pull request|PR)\s*#?\d+\b|(?<![\w&:/'\"#-])#\d{1,5}\b(?![\w-])", re.I)


def _user_facing_files():
    for name in USER_FACING:
        p = ROOT / name
        files = [p] if p.is_file() else sorted(p.rglob("*")) if p.is_dir() else []
        for f in files:
            if (f.is_file() and f.suffix in (".md", ".py", ".toml", ".txt", ".yml", ".yaml", ".cff")
                    and "__pycache__" not in f.parts and "cache" not in f.relative_to(ROOT).parts[:2]):
                yield f


def test_the_issue_pattern_catches_what_it_must():
    for bad in ("measured, issue 10", "stated in issue 10", "see #12", "(issue #7)", "Issue 14: refused", "PR 3"):
        assert ISSUE_REF.search(bad), bad
    for good in ("color:#222", "#2ca02c", "## Heading", "seeds 0-11", "Figure 10", "`#` comment"):
        assert not ISSUE_REF.search(good), good


def test_no_user_facing_file_names_an_issue():
    hits = []
    for f in _user_facing_files():
        for n, line in enumerate(f.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            m = ISSUE_REF.search(line)
            if m:
                hits.append(f"{f.relative_to(ROOT)}:{n}: {m.group(0)!r}")
    assert not hits, "user-facing text names the project's development; say where and when it was measured instead:\n" + "\n".join(hits)


def test_the_parameter_tables_list_every_parameter():
    hooks = _site_hooks()
    text = (ROOT / "docs" / "estimators.md").read_text()
    markers = hooks.PARAMS.findall(text)
    assert ("estimator", "fastslam") in markers
    import algorithms

    for kind, name in markers:
        table = hooks.parameter_table(kind, name)
        entry = (algorithms.ESTIMATORS if kind == "estimator" else algorithms.OPTIMISERS).get(name)
        for key in entry.defaults():
            assert f"| `{key}` |" in table, f"{name}: {key}"


def test_every_page_that_states_a_measurement_says_where_and_how_to_rerun_it():
    measurement = re.compile(r"\b\d+(?:\.\d+)?\s?(?:ms|s|min|m|%)(?![\w/])")
    for page in [README, *sorted((ROOT / "docs").glob("*.md"))]:
        text = page.read_text(encoding="utf-8")
        if page.name in ("api.md", "cli.md") or "--8<--" in text and len(text) < 400:
            continue  # generated, or a snippet of a top-level file
        prose = re.sub(r"```.*?```", "", text, flags=re.S)
        if measurement.search(prose):
            assert re.search(r"[Mm]easured on the 2-core development machine", text), f"{page.name}: where was it measured?"
            assert re.search(r"`(?:fastslam-bench|python -m pytest) [^`]+`", text), f"{page.name}: how is it rerun?"
