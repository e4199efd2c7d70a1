"""Reports: Markdown + self-contained HTML from a results table, matching the paper's Figures 1-10
and Table 1, plus the statistics the paper lacks (confidence intervals, paired tests, degeneration
diagnostics, a claims table).

Input is either a results store (``results/<suite>/`` with ``runs/``) or a report folder that
holds ``results.csv`` and ``series.npz`` (what a report writes beside itself, so a committed report
can be regenerated from committed files: ``fastslam-bench report reports/paper -o reports/paper``).
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # before any submodule imports pyplot: reports render without a display

# name -> the submodule that defines it; loaded on first use, so that drawing one run's map.png
# (bench.report.plots) does not import the statistics (scipy) and the tables (pandas) as well
_WHERE = {
    "document": ("Doc", "_suite_heading", "real_section", "render_report"),
    "figures": ("fig_degeneration", "fig_maps_and_paths", "fig_noise", "fig_noise_curves", "fig_real_ess",
                "fig_real_maps", "fig_sweep_deviation", "fig_sweep_maps", "fig_time_vs_n", "fig_xy"),
    "inputs": ("collect", "save_compact"),
    "reference": ("GMAPPING_30", "PAPER_TABLE1", "PUBLISHED_REAL"),
    "stats": ("ALPHA", "VERDICT_RULE", "degradation_slopes", "fmt_ci", "interaction_verdict", "mean_ci", "paired",
              "rank_biserial", "verdict", "wilcoxon"),
    "style": ("CORRECTED", "ESTIMATORS_ORDER", "FASTSLAM_VARIANTS", "LABELS", "REAL_ESTIMATORS", "colour", "label"),
    "tables": ("ACCURACY_COLUMNS", "NOISE_COLUMNS", "accuracy_table", "claims", "comparisons", "failures_table",
               "noise_claims", "real_table", "table1"),
}
_MODULE_OF = {name: mod for mod, names in _WHERE.items() for name in names}

__all__ = sorted(n for n in _MODULE_OF if not n.startswith("_"))


def __getattr__(name):
    mod = _MODULE_OF.get(name)
    if mod is None:
        raise AttributeError(f"module 'bench.report' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"bench.report.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_MODULE_OF))
