"""Plant sets: the plants a robust design is certified for, and the plants it is verified on.

A spec's ``uncertainty`` section names the set (ILC-NOTES sections 4-5):

- ``vertices``: listed plants. The certificate covers each vertex in the design loop. Without
  feedback it also covers their convex hull (H is linear in the plant's Markov parameters and
  the iteration bounds are convex in H); with feedback the closed-loop H is not affine in the
  plant, so the hull is only sampled by the drawn plants (``proof`` is False). The
  verification draws random convex combinations ``sum_i w_i G_i`` of the vertex plants (a
  parallel connection, whose Markov parameters are the same combination).
- ``interval``: task variables that enter the plant's coefficients, each in ``[low, high]``. The
  certificate covers a grid of ``grid`` points per parameter, corners included: a sampled set,
  not a proof for the whole box. The verification draws uniform samples.
- ``multiplicative``: ``h_m = (I + Delta) hhat_m`` with ``||Delta||_2 <= sigma_m`` on the first
  Markov block (5.23). For SISO plants the set of ``h_m`` is the interval between the two
  vertices ``(1 -+ sigma_m) G``, which cover it exactly (and, without feedback, the scaled
  lifted models too); for MIMO plants the vertices are
  ``(I + Delta_j) G`` for sampled ``Delta_j`` of norm ``sigma_m`` (a sampled set; the (5.24)
  bound of a target-dynamics law is the proof there).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from optilc.design import plants as plant_builders
from optilc.errors import SpecError

__all__ = ["PlantSet", "build_plant_set"]


@dataclass(frozen=True, eq=False)
class PlantSet:
    """Loops around the plants of an uncertainty set.

    Attributes
    ----------
    kind : str
        ``vertices``, ``interval`` or ``multiplicative``.
    description : str
        What the set is, in words, for the certificate and the report.
    covered : tuple of TwoDofLoop
        Loops the certificate is computed on (vertices, grid points).
    drawn : tuple of TwoDofLoop
        Loops drawn at random (seeded) for the verification.
    proof : bool
        True when covering ``covered`` proves the claim for the whole set (vertices of a
        convex set); False for a sampled set (a grid, sampled MIMO Delta).
    sigma_m : float or None
        The multiplicative bound, when the set is given that way.
    """

    kind: str
    description: str
    covered: tuple
    drawn: tuple
    proof: bool
    sigma_m: float | None = None


def build_plant_set(spec, loop, *, variables: dict[str, float], files=None) -> PlantSet | None:
    """The plant set of ``spec.uncertainty`` around the design ``loop`` (None without one).

    ``files`` (an :class:`~optilc.design.input_files.InputFiles`) is where a plant's CSV file
    comes from (default: the spec's folder).
    """
    uncertainty = spec.uncertainty
    if uncertainty is None:
        return None
    if files is None:
        from optilc.design.input_files import InputFiles

        files = InputFiles.of(spec)
    rng = np.random.default_rng(uncertainty.seed)
    if uncertainty.kind == "vertices":
        return _vertices(spec, loop, uncertainty, rng, variables, files)
    if uncertainty.kind == "interval":
        return _interval(spec, loop, uncertainty, rng, variables, files)
    return _multiplicative(loop, uncertainty, rng)


def _check_channels(plant, loop, path: str) -> None:
    if (plant.nu, plant.ny) != (loop.nu, loop.ny):
        raise SpecError(f"expected a plant with {loop.nu} input(s) and {loop.ny} output(s) like the design "
                        f"model, got {plant.nu} and {plant.ny}", path=path)


def _vertices(spec, loop, uncertainty, rng, variables, files) -> PlantSet:
    import control

    from optilc.models.linear import LinearPlant

    vertices = []
    for index, model in enumerate(uncertainty.plants):
        path = f"uncertainty.plants[{index}]"
        if model.dt is not None and abs(model.dt - spec.dt) > 1e-12 * spec.dt:
            raise SpecError(f"expected the plant's sample time {spec.dt:g} s or none, got {model.dt:g}",
                            path=f"{path}.dt")
        plant = plant_builders.build(model, dt=spec.dt, path=path, default_domain="continuous",
                                     variables=variables, files=files)
        _check_channels(plant, loop, path)
        vertices.append(plant)
    drawn = []
    for draw in range(uncertainty.samples):
        weights = rng.dirichlet(np.ones(len(vertices)))
        combined = weights[0] * vertices[0].system
        for weight, vertex in zip(weights[1:], vertices[1:]):
            combined = control.parallel(combined, weight * vertex.system)
        drawn.append(loop.with_plant(LinearPlant(combined, name="drawn_plant",
                                                 description=f"convex combination {np.round(weights, 3)}")))
    # Open loop, the lifted H is linear in the plant's Markov parameters, so the vertices cover
    # the hull; in a feedback loop the closed-loop H is not affine in G and they do not.
    open_loop = loop.feedback is None
    description = (f"{len(vertices)} vertex plants and their convex hull" if open_loop else
                   f"{len(vertices)} vertex plants (in a feedback loop the closed-loop model is not affine in the "
                   "plant, so the vertices do not cover the hull)")
    return PlantSet(kind="vertices", description=description,
                    covered=tuple(loop.with_plant(v) for v in vertices), drawn=tuple(drawn), proof=open_loop)


def _interval(spec, loop, uncertainty, rng, variables, files) -> PlantSet:
    names = list(uncertainty.parameters)
    unknown = [name for name in names if name not in spec.task.variables]
    if unknown:
        raise SpecError(f"expected task variables (declared in task.variables: "
                        f"{', '.join(spec.task.variables) or 'none'}), got {', '.join(unknown)}",
                        path="uncertainty.parameters")
    grids = [np.linspace(*uncertainty.parameters[name], uncertainty.grid) for name in names]

    def loop_at(values: dict) -> object:
        plant = plant_builders.build(spec.plant, dt=spec.dt, path="plant", default_domain="continuous",
                                     variables={**variables, **values}, files=files)
        return loop.with_plant(plant)

    covered = tuple(loop_at(dict(zip(names, point))) for point in itertools.product(*grids))
    drawn = tuple(loop_at({name: rng.uniform(*uncertainty.parameters[name]) for name in names})
                  for _ in range(uncertainty.samples))
    ranges = ", ".join(f"{name} in [{low:g}, {high:g}]" for name, (low, high) in uncertainty.parameters.items())
    return PlantSet(kind="interval", description=f"interval parameters {ranges}: a grid of {len(covered)} plants "
                    f"({uncertainty.grid} per parameter, corners included)", covered=covered, drawn=drawn,
                    proof=False)


def _multiplicative(loop, uncertainty, rng) -> PlantSet:
    from optilc.models.linear import LinearPlant

    sigma = uncertainty.sigma_m
    ny = loop.ny

    def scaled(delta: np.ndarray, label: str):
        import control

        gain = control.ss([], [], [], np.eye(ny) + delta, loop.dt)
        return loop.with_plant(LinearPlant(control.series(loop.plant.system, gain), name="scaled_plant",
                                           description=label))

    def random_delta(norm_bound: float) -> np.ndarray:
        delta = rng.standard_normal((ny, ny))
        return norm_bound * delta / np.linalg.norm(delta, 2)

    if ny == 1:
        covered = tuple(scaled(np.array([[s * sigma]]), f"(1 {'+' if s > 0 else '-'} {sigma:g}) G") for s in (-1, 1))
        # (1 + delta) G scales the open-loop lifted H linearly; a feedback loop breaks that.
        proof = loop.feedback is None
    else:
        covered = tuple(scaled(random_delta(sigma), "sampled (I + Delta) G, ||Delta|| = sigma_m")
                        for _ in range(2 * ny * ny + 2))
        proof = False
    drawn = tuple(scaled(random_delta(sigma * rng.uniform()), "drawn (I + Delta) G") for _ in range(uncertainty.samples))
    return PlantSet(kind="multiplicative", description=f"output-multiplicative error ||Delta||_2 <= {sigma:g} on the "
                    "first Markov block", covered=covered, drawn=drawn, proof=proof, sigma_m=sigma)
