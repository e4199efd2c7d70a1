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

from bench.report.document import Doc, _suite_heading, real_section, render_report  # noqa: E402
from bench.report.figures import (fig_degeneration, fig_maps_and_paths, fig_noise, fig_noise_curves, fig_real_ess,  # noqa: E402
                      fig_real_maps, fig_sweep_deviation, fig_sweep_maps, fig_time_vs_n, fig_xy)
from bench.report.inputs import collect, save_compact  # noqa: E402
from bench.report.reference import GMAPPING_30, PAPER_TABLE1, PUBLISHED_REAL  # noqa: E402
from bench.report.stats import (ALPHA, VERDICT_RULE, degradation_slopes, fmt_ci, interaction_verdict, mean_ci, paired,  # noqa: E402
                    rank_biserial, verdict, wilcoxon)
from bench.report.style import CORRECTED, ESTIMATORS_ORDER, FASTSLAM_VARIANTS, LABELS, REAL_ESTIMATORS, colour, label  # noqa: E402
from bench.report.tables import (ACCURACY_COLUMNS, NOISE_COLUMNS, accuracy_table, claims, comparisons, failures_table,  # noqa: E402
                     noise_claims, real_table, table1)

__all__ = ["render_report", "Doc", "collect", "save_compact", "accuracy_table", "table1", "comparisons", "claims",
           "noise_claims", "failures_table", "real_table", "real_section", "mean_ci", "fmt_ci", "paired", "wilcoxon",
           "verdict", "rank_biserial", "degradation_slopes", "interaction_verdict", "VERDICT_RULE", "ALPHA", "colour",
           "label", "LABELS", "FASTSLAM_VARIANTS", "CORRECTED", "ESTIMATORS_ORDER", "REAL_ESTIMATORS", "PAPER_TABLE1",
           "PUBLISHED_REAL", "GMAPPING_30", "ACCURACY_COLUMNS", "NOISE_COLUMNS", "fig_degeneration", "fig_maps_and_paths",
           "fig_noise", "fig_noise_curves", "fig_real_ess", "fig_real_maps", "fig_sweep_deviation", "fig_sweep_maps",
           "fig_time_vs_n", "fig_xy"]
