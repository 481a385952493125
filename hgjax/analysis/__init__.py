"""What a finished run means: statistics, figures, the study's findings, the report.

Plain pandas, scipy, statsmodels and matplotlib on `trials.parquet`; no JAX.
"""
