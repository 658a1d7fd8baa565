"""Artefacts: models of the control system's effect on the signals exchanged between substructures.

An artefact (thesis Definition 18, Eq. 3.4) on a connection is an :class:`ArtefactChain` of elementary
blocks (Table 3.1) built from :class:`ArtefactSpec` s. The co-simulation master feeds it one sample per
synchronisation step and may repeat a step while iterating (Algorithm 1).
"""

from .base import Block
from .blocks import make_artefact
from .chain import ArtefactChain, connection_key
from .spec import PARAMETERS, PER_COMPONENT, ArtefactError, ArtefactSpec

__all__ = ["PARAMETERS", "PER_COMPONENT", "ArtefactChain", "ArtefactError", "ArtefactSpec", "Block",
           "connection_key", "make_artefact"]
