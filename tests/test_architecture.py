"""The layout holds (docs/architecture.md): layers and acyclic packages by import-linter, the ruff
rule set, module sizes, the public names issues asked for, and old import paths that still work.
"""

from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Modules longer than this are split by topic (issue "one house"); the split ones still
#: waiting are listed in LONG_MODULES with their size when last split was planned.
MODULE_LINE_LIMIT = 600


def _tool(name: str) -> str:
    path = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is not installed: it is in the [test] extra of pyproject.toml")
    return path


def test_import_contracts_are_kept():
    """lint-imports: lower layers never import higher ones, no cycle between sibling modules."""
    result = subprocess.run([_tool("lint-imports"), "--no-cache"], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "2 kept, 0 broken" in result.stdout


def test_import_contract_catches_an_upward_import(tmp_path):
    """The layers contract is not vacuous: a model importing the simulation breaks it."""
    copy = tmp_path / "repo"
    shutil.copytree(REPO / "optilc", copy / "optilc", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", copy / "pyproject.toml")
    lifted = copy / "optilc" / "models" / "lifted.py"
    lifted.write_text(lifted.read_text() + "\nfrom optilc.simulation.loop import TwoDofLoop  # noqa: E402,F401\n")
    result = subprocess.run([_tool("lint-imports"), "--no-cache"], cwd=copy, capture_output=True, text=True,
                            env={"PYTHONPATH": str(copy), "PATH": str(Path(sys.executable).parent)})
    assert result.returncode != 0
    assert "optilc.models.lifted -> optilc.simulation.loop" in result.stdout


def test_ruff_passes():
    result = subprocess.run([_tool("ruff"), "check", "optilc", "tests", "bench"], cwd=REPO, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stdout[-3000:]


def test_no_module_over_the_line_limit():
    sizes = {str(path.relative_to(REPO)): len(path.read_text().splitlines())
             for path in (REPO / "optilc").rglob("*.py")}
    too_long = {name: lines for name, lines in sizes.items() if lines > MODULE_LINE_LIMIT}
    assert not too_long, f"modules over {MODULE_LINE_LIMIT} lines: {too_long}"


@pytest.mark.parametrize("path, name", [
    ("optilc", "noise_covariance"), ("optilc", "NoiseCovariance"), ("optilc", "NormOptimal"),
    ("optilc", "PlanarManipulator"), ("optilc.plants", "PlanarManipulator"), ("optilc.plants", "StribeckFriction"),
    ("optilc.plants", "LinearPlant"), ("optilc.plants", "OdePlant"), ("optilc.plants", "build"),
    ("optilc.laws", "NormOptimal"), ("optilc.laws", "ConstrainedNormOptimal"), ("optilc.laws", "FirLaw"),
    ("optilc.laws", "Parameterised"), ("optilc.laws", "Ailc"), ("optilc.analysis", "certify"),
    ("optilc.studies", "assess"), ("optilc.synthesis", "ConstrainedLeastSquares"),
])
def test_public_names(path, name):
    module = importlib.import_module(path)
    assert name in module.__all__
    assert getattr(module, name) is not None


def test_every_name_in_every_all_exists():
    """``from X import *`` works for every module: ``__all__`` names only what the module has."""
    import pkgutil

    import optilc

    missing = []
    for info in pkgutil.walk_packages(optilc.__path__, "optilc."):
        module = importlib.import_module(info.name)
        missing += [f"{info.name}.{name}" for name in getattr(module, "__all__", ()) if not hasattr(module, name)]
    assert not missing, missing


def test_every_law_is_in_laws_all():
    """Every concrete LearningLaw subclass (and the robot laws) is exported by optilc.laws."""
    import inspect

    import optilc.laws as laws
    from optilc.laws.adaptive import RobotLaw
    from optilc.laws.base import LearningLaw

    found = set()
    for path in (REPO / "optilc" / "laws").glob("*.py"):
        module = importlib.import_module(f"optilc.laws.{path.stem}" if path.stem != "__init__" else "optilc.laws")
        for name, value in vars(module).items():
            if inspect.isclass(value) and issubclass(value, (LearningLaw, RobotLaw)) and not name.startswith("_") \
                    and not inspect.isabstract(value) and value.__module__ == module.__name__:
                found.add(name)
    assert found, "no law found"
    assert found <= set(laws.__all__), sorted(found - set(laws.__all__))


def test_every_plant_kind_is_in_optilc_plants():
    import optilc.plants
    from optilc.models import PLANT_KINDS

    for kind, cls in PLANT_KINDS.items():
        assert cls.__name__ in optilc.plants.__all__, kind
        assert getattr(optilc.plants, cls.__name__) is cls
        assert hasattr(cls, "from_spec"), kind


def test_a_law_in_laws_all_is_found_by_its_name(monkeypatch):
    """The builder finds a law by ``name`` among optilc.laws.__all__ (docs/architecture.md: three files)."""
    import optilc.laws
    from optilc.design.builder import build_law
    from optilc.design.input_files import InputFiles
    from optilc.laws import PType

    class MyLaw(PType):
        name = "my_law"

    monkeypatch.setattr(optilc.laws, "MyLaw", MyLaw, raising=False)
    monkeypatch.setattr(optilc.laws, "__all__", [*optilc.laws.__all__, "MyLaw"])
    section = type("Section", (), {"law": "my_law", "eta": 0.5, "delay": None})()
    law = build_law(section, files=InputFiles(base_dir=REPO))
    assert isinstance(law, MyLaw) and law.eta == 0.5


@pytest.mark.parametrize("old, name, new", [
    ("optilc.sim", "TwoDofLoop", "optilc.simulation.loop"),
    ("optilc.sim", "Actuator", "optilc.simulation.actuator"),
    ("optilc.ilc", "run", "optilc.simulation.experiment"),
    ("optilc.ilc", "LearningProblem", "optilc.simulation.problem"),
    ("optilc.lifted", "lift", "optilc.models.lifted"),
    ("optilc.expr", "parse", "optilc.spec.expressions"),
    ("optilc.noise", "noise_covariance", "optilc.analysis.noise"),
    ("optilc.nonlinear", "TrialMap", "optilc.simulation.trial_map"),
    ("optilc.nonlinear", "gain_bounds", "optilc.analysis.nonlinear_gains"),
    ("optilc.plants.linear", "from_transfer_function", "optilc.models.linear"),
    ("optilc.plants.manipulator", "PlanarManipulator", "optilc.models.manipulator"),
    ("optilc.monte_carlo", "monte_carlo_study", "optilc.studies.monte_carlo"),
    ("optilc.robot", "law_from_spec", "optilc.design.robot"),
    ("optilc.robot", "trial_energies", "optilc.studies.robot"),
    ("optilc.synthesis.least_squares", "ConstrainedLeastSquares", "optilc.laws.least_squares"),
])
def test_old_import_paths_work_with_a_deprecation_warning(old, name, new):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated .* use .*{new}"):
        module = importlib.import_module(old)
    assert getattr(module, name) is getattr(importlib.import_module(new), name)


def test_moved_name_of_a_package_warns():
    import optilc.analysis
    from optilc.studies.assessment import assess

    with pytest.warns(DeprecationWarning, match=r"optilc\.analysis\.assess is deprecated .* optilc\.studies"):
        assert optilc.analysis.assess is assess
    with pytest.raises(AttributeError, match="has no attribute 'nothing_here'"):
        optilc.analysis.nothing_here  # noqa: B018


def test_new_paths_import_without_deprecation_warnings():
    code = ("import warnings; warnings.simplefilter('error', DeprecationWarning); import optilc, optilc.cli, "
            "optilc.report, optilc.studies, optilc.design, optilc.synthesis, optilc.plants")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_removed_robot_pipeline_names_say_what_replaced_them():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        sys.modules.pop("optilc.robot", None)
        old = importlib.import_module("optilc.robot")
    with pytest.raises(AttributeError, match=r"optilc\.robot\.run_scheme was removed .*optilc\.design\.build\(spec\)\.run"):
        old.run_scheme  # noqa: B018


def test_deprecation_warnings_are_shown_at_the_users_line(tmp_path):
    """Under Python's default filters a DeprecationWarning shows only when it points at __main__."""
    script = tmp_path / "old.py"
    script.write_text("import optilc.sim\nfrom optilc.analysis import assess\n")
    result = subprocess.run([sys.executable, str(script)], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert f"{script}:1: DeprecationWarning: optilc.sim is deprecated" in result.stderr
    assert f"{script}:2: DeprecationWarning: optilc.analysis.assess is deprecated" in result.stderr


def test_removed_names_and_modules_say_what_replaced_them():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        sys.modules.pop("optilc.robot", None)
        old = importlib.import_module("optilc.robot")
    # A name of the old robot pipeline whose new namesake means something else is refused, not aliased.
    with pytest.raises(AttributeError, match=r"optilc\.robot\.build was removed .* returns the generic Design"):
        old.build  # noqa: B018
    with pytest.raises(ModuleNotFoundError, match=r"optilc\.report\.compare was removed .*report\.robot_section"):
        importlib.import_module("optilc.report.compare")


def test_import_optilc_loads_no_heavy_library():
    """DESIGN.md start-up: solvers, plotting, the schema and python-control load where they are used."""
    heavy = ("osqp", "cvxpy", "matplotlib", "pydantic", "control", "jinja2", "scipy.sparse")
    code = f"import sys, optilc, optilc.cli; print([m for m in {heavy!r} if m in sys.modules])"
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_deprecated_alias_of_a_missing_name_is_an_attribute_error():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        sys.modules.pop("optilc.sim", None)
        old = importlib.import_module("optilc.sim")
    with pytest.raises(AttributeError, match="it moved to optilc.simulation.loop"):
        old.no_such_name  # noqa: B018
