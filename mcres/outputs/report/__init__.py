"""The run report: ``report.html`` and ``report.pdf`` from a run folder (issue 3)."""

from .build import write_report

__all__ = ["write_report"]


