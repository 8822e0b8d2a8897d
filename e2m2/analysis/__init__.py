"""Analysis from the results folder alone: statistics, report, figures, style (no torch)."""
