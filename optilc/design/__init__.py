"""A validated spec turned into objects: plants, plant sets, the loop, signals and the learning law.

``design.build(spec)`` gives the :class:`Design` (a robot spec's too: :mod:`optilc.design.robot`);
``design.plants.build`` turns one plant or controller section into a plant object.
"""

from optilc.design import plants
from optilc.design.builder import build, build_law, compared_laws, law_of, synthesise_law
from optilc.design.built import Design
from optilc.design.limits import Budget, Estimate, estimate
from optilc.design.plant_sets import PlantSet, build_plant_set
from optilc.design.signals import signal_array

__all__ = ["Budget", "Design", "Estimate", "PlantSet", "build", "build_law", "build_plant_set", "compared_laws",
           "estimate", "law_of", "plants", "signal_array", "synthesise_law"]
