"""mkdocs hooks of the documentation site (listed under ``hooks:`` in mkdocs.yml).

- The CLI reference is written from the real argparse parser at build time: ``docs/cli.md`` holds
  a marker, ``<!-- cli-reference -->``, that is replaced by :func:`cli_reference`, so the page
  cannot drift from the code. ``tests/test_docs.py`` checks that every subcommand and option is on it.
- The committed reports (``reports/<name>/README.md``, their figures and ``report.html``) become
  pages of the site under ``reports/<name>/``, so the documentation links to the very files the
  numbers come from, and a report that links to a missing figure fails ``mkdocs build --strict``.

Needs nothing beyond mkdocs itself and the installed package.
"""
from __future__ import annotations

import argparse
import inspect
import re
from pathlib import Path

MARKER = "<!-- cli-reference -->"
PARAMS = re.compile(r"<!-- parameters: (estimator|optimiser) ([\w.-]+) -->")
ROOT = Path(__file__).resolve().parents[2]
REPORTS = ("paper", "real", "noise", "corridors")


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _arguments(sp: argparse.ArgumentParser) -> list[str]:
    rows = ["| argument | default | what |", "| --- | --- | --- |"]
    for a in sp._actions:
        if isinstance(a, argparse._HelpAction):
            continue
        if a.option_strings:
            name = ", ".join(f"`{s}`" for s in a.option_strings)
            if a.nargs != 0:
                name += f" `{a.metavar or a.dest.upper()}`"
        else:
            name = f"`{a.metavar or a.dest}`" + (" (optional)" if a.nargs in ("?", "*") else "")
        what = a.help or ""
        if a.choices:
            what = (what + "; " if what else "") + "one of " + ", ".join(f"`{c}`" for c in a.choices)
        if isinstance(a, argparse._AppendAction):
            what = (what + " " if what else "") + "(repeatable)"
        if a.required and a.option_strings:
            what = "**required**; " + what
        default = "" if a.default is None or a.default is False or a.default == argparse.SUPPRESS else f"`{a.default}`"
        rows.append(f"| {name} | {default} | {_cell(what)} |")
    return rows


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The parser's subcommands by name, in the order they were added."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The Markdown of every subcommand of ``fastslam-bench``: its summary, usage and arguments."""
    if parser is None:
        from bench.cli import build_parser

        parser = build_parser()
    helps = {}
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in a._choices_actions}
    out = []
    for name, sp in subcommands(parser).items():
        out += [f"## `{name}`", "", (helps.get(name) or "").rstrip(".") + ".", "",
                "```text", sp.format_usage().strip().replace("usage: ", "", 1), "```", ""]
        out += _arguments(sp) + [""]
        nested = subcommands(sp)
        for sub_name, ssp in nested.items():
            out += [f"### `{name} {sub_name}`", "", "```text", ssp.format_usage().strip().replace("usage: ", "", 1), "```", ""]
            out += _arguments(ssp) + [""]
    return "\n".join(out)


def _comments(cls) -> dict[str, str]:
    """The comment after each field of a Config dataclass, read from its source."""
    out = {}
    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return out
    for line in src.splitlines():
        m = re.match(r"\s+(\w+)\s*:[^=]+=.*?#\s*(.*)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def parameter_table(kind: str, name: str) -> str:
    """Every parameter of a registered estimator or optimiser: its default and the comment beside it
    in the source (the reason, where the source gives one)."""
    import algorithms

    registry = algorithms.ESTIMATORS if kind == "estimator" else algorithms.OPTIMISERS
    entry = registry.get(name)
    notes = _comments(entry.cls.Config)
    rows = ["| parameter | default | what, and why |", "| --- | --- | --- |"]
    for key, value in entry.defaults().items():
        rows.append(f"| `{key}` | `{value!r}` | {_cell(notes.get(key, ''))} |")
    return "\n".join(rows)


def on_page_markdown(markdown, page, config, files):
    if MARKER in markdown:
        markdown = markdown.replace(MARKER, cli_reference())
    return PARAMS.sub(lambda m: parameter_table(m.group(1), m.group(2)), markdown)


def on_files(files, config):
    from mkdocs.structure.files import File

    for name in REPORTS:
        folder = ROOT / "reports" / name
        if not folder.is_dir():
            continue
        for f in sorted(folder.rglob("*")):
            if f.is_file() and (f.suffix in (".md", ".png", ".html", ".svg")):
                rel = f.relative_to(ROOT).as_posix()
                if files.get_file_from_path(rel) is None:
                    files.append(File(rel, str(ROOT), config["site_dir"], config["use_directory_urls"]))
    return files
