"""The improved law's models of the rig, each with the same interface: fit to the played pairs,
predict a drive's response, make the Newton step.

- :class:`GreyBoxModel` (:mod:`.greybox`): the identified FRF with a factor per channel and line
  and an even term of each channel's velocity, for any rig and any channels;
- :class:`PhysicalModel` (:mod:`.physical`): the specimen's own model class (the bus) with its
  scales fitted, run on the plates the rig measured, and the lab's model of its inner loop
  (:class:`ServoModel`).

:class:`RecordGrid`, :func:`pool_lines` and :func:`shrunk_ratio` (:mod:`._grid`) are the grid
and the two conventions both fits follow (see :mod:`rpc.iteration._lawsettings`).
"""

from ._grid import RecordGrid, pool_lines, prior_energy, shrunk_ratio
from .greybox import GreyBoxModel, even_feature, fit_grey_box, newton_step, pair_features, \
    response_change, velocity
from .physical import PhysicalModel, ServoModel, SpecimenModel, SpecimenRef, bus_with_scales, \
    default_specimen_file, fitted_names, load_specimen, plate_records

__all__ = ["RecordGrid", "pool_lines", "prior_energy", "shrunk_ratio", "GreyBoxModel", "velocity",
           "even_feature", "pair_features", "fit_grey_box", "response_change", "newton_step",
           "PhysicalModel", "SpecimenModel", "SpecimenRef", "ServoModel", "plate_records",
           "fitted_names", "bus_with_scales", "default_specimen_file", "load_specimen"]
