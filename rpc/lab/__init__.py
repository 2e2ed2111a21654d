"""The lab's side: any rig, through the offline loop of files a lab runs with its own controller
(issue 13), and the drive as a file.

The toolkit writes a drive file, the lab's rig controller plays it and records a response file,
the toolkit reads that and writes the next drive:

- :mod:`rpc.lab.play`: :func:`play_on_simulated_rig` plays a drive on the simulated rig and
  returns every measured response channel (the ``rpc play`` command: the stand-in for the lab in
  tests and demonstrations, and a check of a drive before a lab run);
- :mod:`rpc.lab.responses`: the names of the files exchanged, the errors of the external
  workflow, a recorded response read and checked against its drive;
- :mod:`rpc.lab.identify`: :func:`identify_external` writes the identification drive
  ``DIR/excitation.drv`` (its design in the RPC III header), and once
  ``DIR/excitation_response.{rsp,h5,csv}`` exists estimates the FRF from the pair with
  :func:`rpc.identify.identify_from_records`;
- :mod:`rpc.lab.iterate`: :func:`iterate_external` runs one call of the drive iteration per
  drive played;
- :mod:`rpc.lab.drivefile`: the final drive as a file, its limits and at-rest check in the
  file's metadata, and the safety sidecar beside each drive.

Every refusal raises :class:`ExternalError` (one line in the ``rpc`` group) before anything is
written.  See docs/lab.md.
"""

from .drivefile import (drive_check_record, read_drive_check, safety_header, safety_record,
                        write_drive_file, write_safety_sidecar)
from .identify import ExternalIdentification, excitation_design, identify_external, write_identification_drive
from .iterate import ExternalStep, iterate_external
from .play import RIGS, play_on_simulated_rig
from .responses import (EXCITATION_DRIVE, EXCITATION_RECORD, EXCITATION_RESPONSE, RESPONSE_SUFFIXES,
                        ExternalError, ExternalExistsError, drive_name, find_response, read_response,
                        response_stem)

__all__ = ["drive_check_record", "read_drive_check", "safety_header", "safety_record", "write_drive_file",
           "write_safety_sidecar", "EXCITATION_DRIVE", "EXCITATION_RECORD", "EXCITATION_RESPONSE",
           "RESPONSE_SUFFIXES", "RIGS",
           "ExternalError", "ExternalExistsError", "ExternalIdentification", "ExternalStep", "drive_name",
           "excitation_design", "find_response", "identify_external", "iterate_external",
           "play_on_simulated_rig", "read_response", "response_stem", "write_identification_drive"]
