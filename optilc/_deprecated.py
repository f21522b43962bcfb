"""Old import paths (optilc 0.1 before the layered packages), kept for one release.

``import optilc.sim`` or ``from optilc.analysis import assess`` still works and warns with a
``DeprecationWarning`` that names the new place. An old module becomes a module object whose
attributes are looked up, in order, in the modules that now hold its contents.

This module imports nothing of optilc at import time (the new modules are imported by name
when an old one is used), so it sits outside the layers of the import contract.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
import warnings

__all__ = ["MOVED_MODULES", "MOVED_NAMES", "REMOVED_MODULES", "REMOVED_NAMES", "install", "moved_name"]

#: Old module -> the modules that now hold what it held, searched in order.
MOVED_MODULES: dict[str, tuple[str, ...]] = {
    "optilc.expr": ("optilc.spec.expressions",),
    "optilc.lifted": ("optilc.models.lifted",),
    "optilc.trajectories": ("optilc.models.trajectories",),
    "optilc.basis": ("optilc.models.basis",),
    "optilc.prefilter": ("optilc.models.prefilter", "optilc.analysis.prefilter"),
    "optilc.plants.linear": ("optilc.models.linear",),
    "optilc.plants.ode": ("optilc.models.ode",),
    "optilc.plants.manipulator": ("optilc.models.manipulator",),
    "optilc.sim": ("optilc.simulation.loop", "optilc.simulation.actuator"),
    "optilc.ilc": ("optilc.simulation.experiment", "optilc.simulation.problem",
                   "optilc.simulation.disturbances"),
    "optilc.noise": ("optilc.analysis.noise", "optilc.simulation.disturbances"),
    "optilc.nonlinear": ("optilc.simulation.trial_map", "optilc.analysis.nonlinear_gains", "optilc.analysis.newton",
                         "optilc.analysis.along_trials"),
    "optilc.identification": ("optilc.analysis.markov_estimation",),
    "optilc.trial_identification": ("optilc.studies.identification",),
    "optilc.delay_study": ("optilc.studies.delay",),
    "optilc.monte_carlo": ("optilc.studies.monte_carlo",),
    "optilc.comparison": ("optilc.studies.comparison",),
    "optilc.plant_sets": ("optilc.design.plant_sets",),
    "optilc.robot": ("optilc.design.robot", "optilc.studies.robot"),
    "optilc.synthesis.least_squares": ("optilc.laws.least_squares",),
}

#: Names that are gone, with what replaced them (the robot arm's own pipeline became the one loop).
REMOVED_NAMES: dict[tuple[str, str], str] = {
    **{("optilc.robot", name): "the arm is a plant of optilc.simulation.loop.TwoDofLoop and the robot laws run in "
                               "the generic experiment: optilc.design.build(spec).run(law)"
       for name in ("TrialSimulator", "RobotTrial", "TrialSummary", "SchemeResult", "run_scheme", "run_schemes",
                    "RobotDesign", "verify")},
    ("optilc.robot", "RobotStudy"): "optilc.studies.robot.robot_study (energies and the step-halving check)",
    ("optilc.robot", "trial_energy"): "optilc.studies.robot.trial_energies (of a History)",
    ("optilc.robot", "build"): "optilc.design.build(spec), which returns the generic Design",
    ("optilc.robot", "step_halving"): "optilc.studies.robot.step_halving(built, law, history)",
    ("optilc.robot", "ideal_learning_input"): "optilc.studies.robot.ideal_learning_input (arm, law, reference, ...)",
}

#: Modules that are gone, with what replaced them.
REMOVED_MODULES: dict[str, str] = {
    "optilc.report.compare": "the robot sections are part of the design report: optilc.report.robot_section",
}

#: Names that left a package which still exists: (package, name) -> new module.
MOVED_NAMES: dict[tuple[str, str], str] = {
    ("optilc.analysis", "assess"): "optilc.studies.assessment",
    ("optilc.analysis", "Assessment"): "optilc.studies.assessment",
}


def _warn(old: str, new: str) -> None:
    """Warn, attributed to the user's line (past this module, the import system and package hooks)."""
    warnings.warn(f"{old} is deprecated and will be removed in optilc 0.3; use {new}",
                  DeprecationWarning, stacklevel=_caller_stacklevel())


def _caller_stacklevel() -> int:
    """The ``stacklevel`` of the first frame outside this module and the package ``__getattr__`` hooks.

    ``warnings.warn`` itself passes over the import system's frames (``importlib._bootstrap``),
    so they are not counted here.
    """
    frame, level = sys._getframe(2), 2
    while frame is not None:
        name = frame.f_code.co_filename
        if name.startswith("<frozen importlib"):
            frame = frame.f_back
            continue
        if name != __file__ and frame.f_code.co_name != "__getattr__":
            break
        frame, level = frame.f_back, level + 1
    return level


def moved_name(package: str, name: str):
    """The object ``package.name`` that moved away, with a DeprecationWarning (else AttributeError)."""
    target = MOVED_NAMES.get((package, name))
    if target is None:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    _warn(f"{package}.{name}", f"{target}.{name}")
    return getattr(importlib.import_module(target), name)


class _AliasModule(types.ModuleType):
    """An old module: attributes come from the modules that now hold them."""

    def __init__(self, name: str, targets: tuple[str, ...]):
        super().__init__(name, f"Deprecated alias of {', '.join(targets)}.")
        self.__targets = targets

    def __getattr__(self, attribute: str):
        if attribute.startswith("__"):
            raise AttributeError(attribute)
        replaced = REMOVED_NAMES.get((self.__name__, attribute))
        if replaced is not None:  # checked first: a new name may stand where an old one with another meaning was
            raise AttributeError(f"{self.__name__}.{attribute} was removed in optilc 0.2: {replaced}")
        for target in self.__targets:
            module = importlib.import_module(target)
            if hasattr(module, attribute):
                return getattr(module, attribute)
        raise AttributeError(f"module {self.__name__!r} has no attribute {attribute!r} (it moved to "
                             f"{' or '.join(self.__targets)})")


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old module names that no file holds any more."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED_MODULES:
            return importlib.util.spec_from_loader(fullname, self)
        if fullname in REMOVED_MODULES:
            raise ModuleNotFoundError(f"{fullname} was removed in optilc 0.2: {REMOVED_MODULES[fullname]}",
                                      name=fullname)
        return None

    def create_module(self, spec):
        targets = MOVED_MODULES[spec.name]
        _warn(spec.name, " / ".join(targets))
        return _AliasModule(spec.name, targets)

    def exec_module(self, module):
        pass


def install() -> None:
    """Put the finder of old names at the end of ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, _AliasFinder) for finder in sys.meta_path):
        sys.meta_path.append(_AliasFinder())
