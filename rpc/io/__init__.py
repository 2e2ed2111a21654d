"""File formats: HDF5 schema v1, MTS RPC III, CSV, road profiles (see ``docs/file-formats.md``).

Public API::

    # HDF5 (rpc.io.hdf5)
    write_signals(path, {"responses": th, ...}, *, meta=None, force=False)
    read_signals(path) -> dict[str, TimeHistory]
    read_timehistory(path, group=None) -> TimeHistory
    write_frf(path, frf | **fields, *, force=False);  read_frf(path) -> FrequencyResponse
    frf_from_fields(freq, H, input_names, output_names, input_units, output_units, extras, meta)
    FRFData: another name of identification.FrequencyResponse, the one FRF type
    write_run(path, arrays, signals, meta, *, force=False);  read_run(path) -> RunData
        (a run file carries the SHA-256 of its content, checked by every reader and validate)
    validate(path) -> list[str];  check(path) -> content;  file_info(path) -> dict
    # RPC III (rpc.io.rpc3)
    read_rpc3(path, *, default_unit=None);  write_rpc3(path, th, *, data_type, byte_order, ...)
    read_rpc3_header(path) -> dict[str, str]
    # CSV (rpc.io.csv)
    read_csv(path, *, default_unit=None);  write_csv(path, th, *, force=False)
    # road profiles: column text, ERD v2 text (rpc.io.profile)
    read_profile(path, *, format="auto", channels=None) -> plant.road.RoadProfile
    write_profile(profile, path, *, format="auto", force=False, title=None)
    # any format, by extension (rpc.io.formats)
    read_timehistory_any(path, *, group=None, default_unit=None)
    write_timehistory_any(path, th, *, force=False, group=None, **rpc3_options)
    record_extent(path, *, group=None) -> (channels, samples, fs) | None, from the header alone
    # signal checks shared by all readers and writers
    check_signal(th, path, what=None);  stack_channels(path, channels, names)

Every writer writes to a temporary file in the target folder and moves it into
place atomically; an existing file is replaced only with ``force=True``.
"""

from ._checks import check_signal, stack_channels
from .csv import read_csv, write_csv
from .errors import (
    CSVError,
    FileFormatError,
    OutputExistsError,
    RPC3Error,
    SchemaError,
    SignalDataError,
    UnsupportedFormatError,
)
from .formats import FORMAT_BY_EXTENSION, format_of, read_timehistory_any, record_extent, write_timehistory_any
from .hdf5 import (
    FORMAT_VERSION,
    FRFData,
    RunData,
    frf_from_fields,
    check,
    file_info,
    read_frf,
    read_run,
    read_signal_file,
    read_signals,
    read_timehistory,
    validate,
    write_frf,
    write_run,
    write_signals,
)
from .profile import MIN_PROFILE_SAMPLES, ProfileFormatError, read_profile, write_profile
from .rpc3 import read_rpc3, read_rpc3_header, write_rpc3

__all__ = [
    # errors
    "FileFormatError", "UnsupportedFormatError", "SchemaError", "RPC3Error", "CSVError",
    "SignalDataError", "ProfileFormatError", "OutputExistsError",
    # HDF5
    "FORMAT_VERSION", "FRFData", "RunData", "write_signals", "read_signals", "read_timehistory",
    "write_frf", "read_frf", "frf_from_fields", "write_run", "read_run", "validate", "check", "file_info",
    "read_signal_file",
    # RPC III
    "read_rpc3", "read_rpc3_header", "write_rpc3",
    # CSV
    "read_csv", "write_csv",
    # road profiles
    "read_profile", "write_profile", "MIN_PROFILE_SAMPLES",
    # dispatch and checks
    "FORMAT_BY_EXTENSION", "format_of", "read_timehistory_any", "write_timehistory_any",
    "record_extent", "check_signal", "stack_channels",
]
