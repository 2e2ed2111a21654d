"""The lab's side: drive files, and the offline loop of files a lab plays on its own rig.

- :mod:`rpc.lab.drivefile`: the final drive as a file, its limits and at-rest check in the
  file's metadata, and the safety sidecar beside each drive;
- :mod:`rpc.lab.iterate`: the simulated rig as a stand-in for the lab, response files,
  the external identification and the external iteration (docs/lab.md).
"""

from .drivefile import (drive_check_record, read_drive_check, safety_header, safety_record,
                        write_drive_file, write_safety_sidecar)
from .iterate import (EXCITATION_DRIVE, EXCITATION_RESPONSE, RESPONSE_SUFFIXES, RIGS, ExternalError,
                       ExternalExistsError, ExternalIdentification, ExternalStep, drive_name,
                       excitation_design, find_response, identify_external, iterate_external, play_drive,
                       read_response, response_stem, write_identification_drive)

__all__ = ["drive_check_record", "read_drive_check", "safety_header", "safety_record", "write_drive_file",
           "write_safety_sidecar", "EXCITATION_DRIVE", "EXCITATION_RESPONSE", "RESPONSE_SUFFIXES", "RIGS",
           "ExternalError", "ExternalExistsError", "ExternalIdentification", "ExternalStep", "drive_name",
           "excitation_design", "find_response", "identify_external", "iterate_external", "play_drive",
           "read_response", "response_stem", "write_identification_drive"]
