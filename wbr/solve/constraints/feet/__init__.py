"""Foot contacts: a pure state machine (``state``) and its placo tasks (``wiring``)."""

from wbr.solve.constraints.feet.state import FeetState, FootCommand, FootGeometry, settle
from wbr.solve.constraints.feet.wiring import FootContacts, foot_geometry

__all__ = ["FeetState", "FootCommand", "FootContacts", "FootGeometry", "foot_geometry", "settle"]
