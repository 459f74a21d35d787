"""Controllers for a ``parallel_env``: the shared local policy, the hierarchy, the flat baseline."""

from .flat import FlatController
from .hierarchical import HierarchicalController, ik_hierarchy, load_hierarchical, scripted
from .local import LocalController

__all__ = ["FlatController", "HierarchicalController", "LocalController", "ik_hierarchy", "load_hierarchical",
           "scripted"]
