"""The former home of the array maths and the record layout: the names of :mod:`.maths` and :mod:`.record`."""

from .maths import *  # noqa: F403
from .maths import Array, _np_clip  # noqa: F401
from .record import (  # noqa: F401
    SEGMENT_CORE,
    SEGMENT_FIELDS,
    SEGMENT_LAYOUT,
    SLOT_SIZE,
    Record,
    coordinator_obs_size,
    neighbour_tables,
    record_layout,
    segment_obs_size,
    segment_observations,
    state_size,
)
