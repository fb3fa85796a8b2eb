"""Reporting: the collected records, the paper's tables, claims and verdicts, figures, the report and the
committed reference runs (`python -m runners.reporting.<module>`)."""
