"""The report of a run: report.html (self-contained) and plots/*.png, after the paper's figures."""
