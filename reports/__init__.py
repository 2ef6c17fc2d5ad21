"""Reports from stored result rows: leaderboards (markdown, CSV), plots, report.md.

Reports read rows and artefacts under a results folder and never recompute a metric."""
