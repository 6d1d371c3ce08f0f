"""The deactuation experiment on any plant: what ``twin simulate`` runs, and each job of
``twin compare`` / ``twin sweep``, on the twin or on the rig.

The command line only parses, calls these and prints. Here: the controller's design on the
nominal twin, the perturbation of the plant, the release row and the period count, the
controller on the board where the plant offers it, and the run's decoration (the eq. 7
reference of an impedance controller, the twin's bodies and geometry).

A plant comes from a ``PlantOpener``: a context manager factory given a ``PlantRequest`` that
yields ``(plant, name)`` and leaves the plant safe on exit (the twin: closed; the rig: the
session's end sequence, log finished). ``twin_plant`` opens a ``TwinPlant``; the CLI passes its
own for the rig (a run folder per run, a progress bar, a live view).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import Controller
from twin.experiments.design import ControllerDesign
from twin.experiments.episode import DeactuationSpec, impedance_reference, run_deactuation
from twin.experiments.perturb import Perturbation, perturbed
from twin.experiments.runlog import RunRecord
from twin.physics.config import TwinConfig
from twin.plant import Plant


@dataclass(frozen=True)
class PlantRequest:
    """What a run needs of its plant: the config, a label, and the rows of the run."""

    cfg: TwinConfig  # the plant's (perturbed) config
    label: str  # the run's name (a job label; the controller kind for simulate)
    chamber: int  # released chamber
    release_index: int  # row of the release in the run's log (the rig streams it in its header)
    periods: int  # control periods of the whole run (a progress bar's total)


PlantOpener = Callable[[PlantRequest], AbstractContextManager[tuple[Plant, str]]]


@contextlib.contextmanager
def twin_plant(request: PlantRequest) -> Iterator[tuple[Plant, str]]:
    """A ``TwinPlant`` of ``request.cfg``, closed on exit."""
    from twin.physics.twin_plant import TwinPlant

    plant = TwinPlant(request.cfg)
    try:
        yield plant, "twin"
    finally:
        plant.close()


def deactuation_spec(cfg: TwinConfig, opposite: bool = True) -> DeactuationSpec:
    return DeactuationSpec.from_config(cfg.experiment, opposite_chamber=opposite)


def plant_request(cfg: TwinConfig, label: str, spec: DeactuationSpec) -> PlantRequest:
    """The request for one deactuation of ``spec`` on ``cfg`` (its release row and length)."""
    ts = cfg.sim.control_period_s
    return PlantRequest(
        cfg,
        label,
        spec.chamber,
        release_index=round(spec.pre_release_s / ts),  # run_deactuation's release row
        periods=round((spec.pre_release_s + spec.duration_s) / ts),
    )


def run_one(
    ctrl: Controller,
    cfg: TwinConfig,
    *,
    kind: str,
    params: dict[str, Any],
    opener: PlantOpener | None = None,
    label: str | None = None,
    on_board: bool | None = None,
    opposite: bool = True,
) -> RunRecord:
    """One deactuation of ``ctrl`` (a ``kind`` controller with flat SI ``params``) on a plant of
    ``cfg`` from ``opener`` (default: the twin), decorated.

    ``on_board``: True runs the release under the controller on the plant's board (the plant
    must offer ``controller_on_board``, ``twin.plant.OnBoardPlant``); None leaves it out of the
    run's meta (the twin's jobs). ``label``: the job's, kept in the meta when given.
    """
    spec = deactuation_spec(cfg, opposite)
    meta: dict[str, Any] = {"controller": kind, "controller_params": params}
    if label is not None:
        meta["label"] = label
    if on_board is not None:
        meta["on_board"] = on_board
    with (opener or twin_plant)(plant_request(cfg, label or kind, spec)) as (plant, name):
        board = (
            plant.controller_on_board(  # type: ignore[attr-defined]
                ctrl, spec.chamber, opposite=spec.opposite_chamber,
                feed=spec.feed_applied_pressure,
            )
            if on_board
            else None
        )  # fmt: skip
        bodies = plant.reports_body_poses
        run = run_deactuation(plant, ctrl, spec, board=board, record_bodies=bodies,
                              meta={"plant": name, **meta})  # fmt: skip
    decorate(run, cfg, kind, params, bodies=bodies)
    return run


def decorate(
    run: RunRecord, cfg: TwinConfig, kind: str, params: dict[str, Any], *, bodies: bool
) -> None:
    """The setpoint each sample's controller regulates to (``reference_rad``: 0 from the
    release on, NaN where no controller acts), the eq. 7 free response an impedance controller
    should follow (SMC: m, b, k_bar of ``params``) and, for a plant that reports its bodies,
    their names and the geometry."""
    if bodies:
        from twin.physics.body import body_names, geometry_meta

        run.meta["geometry"] = geometry_meta(cfg)
        run.body_names = body_names(cfg)
    ref = np.full(len(run), np.nan)  # before the release and in open loop no controller acts
    if kind != "open":
        ref[run.release_index :] = 0.0  # every closed loop here regulates the body to upright
    run.reference_rad = ref
    if kind == "smc":
        p = params
        run.impedance_reference_rad = impedance_reference(run, p["m"], p["b"], p["k_bar"])


@dataclass
class Simulation:
    """``twin simulate``'s experiment: the controller designed on the nominal twin, run on the
    (perturbed) plant. ``prepare`` designs; ``run`` runs (the CLI writes the controller's files
    in between, so a failed run still says what ran)."""

    kind: str
    params: dict[str, Any]
    design: ControllerDesign
    controller: Controller
    cfg: TwinConfig  # the plant: the nominal config with the perturbations
    opposite: bool = True

    @classmethod
    def prepare(
        cls,
        nominal: TwinConfig,
        kind: str,
        params: dict[str, Any],
        *,
        perturbations: list[Perturbation] | tuple[Perturbation, ...] = (),
        model: Any = None,
        opposite: bool = True,
        progress: Callable[[str], None] | None = None,
    ) -> Simulation:
        design = ControllerDesign(nominal, model=model, progress=progress)
        ctrl = design.controller(kind, params, allow_negative=opposite)
        plant_cfg = perturbed(nominal, list(perturbations))  # --perturb: not the design
        return cls(kind, dict(params), design, ctrl, plant_cfg, opposite)

    def run(self, opener: PlantOpener | None = None, *, on_board: bool = False) -> RunRecord:
        return run_one(self.controller, self.cfg, kind=self.kind, params=self.params,
                       opener=opener, on_board=on_board, opposite=self.opposite)  # fmt: skip
