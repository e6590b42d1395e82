"""The run log's format: column schema with units (``columns``), raw parts and their streaming conversion to
ticks.parquet (``parts``), strict JSON (``strict_json``) and the reader (``read_run``).

``cosim.log.read_run(DIR)`` returns a :class:`Run`: ``ticks`` (pandas, one row per tick), ``units`` and
``descriptions`` (column -> text, also in each Parquet field's metadata), ``events`` and ``manifest``.
"""

from cosim.log.columns import SCHEMA_VERSION, UndescribedColumnError, column
from cosim.log.reader import Run, column_names, read_events, read_run, tick_table

__all__ = ["SCHEMA_VERSION", "Run", "UndescribedColumnError", "column", "column_names", "read_events", "read_run",
           "tick_table"]
