"""Importers for a lab's existing data: per-cycle CSV, raw time-series CSV, the ezloophw logger, calibration CSV.

Every malformed file raises ``ImportFormatError`` (an ImportError) whose message is one line naming
the line number and the problem; mapping problems raise ``WireMappingError``.
"""

from smatui.analysis.importers.calibration import CalibrationData, read_calibration, read_calibration_csv
from smatui.analysis.importers.common import ImportFormatError, WireMappingError
from smatui.analysis.importers.ezloophw import (
    ChannelMatch,
    EzloopLog,
    WireSeries,
    detect_mapping,
    is_ezloophw,
    parse_mapping,
    read_ezloophw,
    resolve_mapping,
)
from smatui.analysis.importers.percycle import read_percycle_csv
from smatui.analysis.importers.timeseries import TimeSeries, derive_cycles, read_timeseries_csv

__all__ = [
    "CalibrationData",
    "ChannelMatch",
    "EzloopLog",
    "ImportFormatError",
    "TimeSeries",
    "WireMappingError",
    "WireSeries",
    "derive_cycles",
    "detect_mapping",
    "is_ezloophw",
    "parse_mapping",
    "read_calibration",
    "read_calibration_csv",
    "read_ezloophw",
    "read_percycle_csv",
    "read_timeseries_csv",
    "resolve_mapping",
]
