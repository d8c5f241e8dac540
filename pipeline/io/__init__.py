"""Reading logs: CSV and Parquet (``logs``), MCAP (``mcap``), and what a log holds (``inspect``).

Readers stream a log in chunks of canonical columns (``t``, ``q``, the wrench), whatever its format.

May import: ``ftcollide.robot`` (joint names and counts) and ``ftcollide.base``.
"""
