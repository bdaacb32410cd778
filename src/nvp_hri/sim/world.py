"""The simulated cell as one world the stage backends share: the PyBullet cell, its UR5, the
simulated operator and the scenario they play.

``nvp-hri demo`` builds one :class:`SimWorld` per run (scenario × seed); ``nvp-hri run`` with
``camera = "sim"`` builds one from the cell file's ``[sim]`` table. The registered backends
``camera = "sim"``, ``pose = "skeleton"``, ``asr = "text"`` and ``robot = "sim"`` then read it
(their ``from_cell`` takes the world from the loop's :class:`~nvp_hri.app.stages.StageContext`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .cell import CellConfig, SimCell
from .operator import OperatorConfig, SimulatedOperator
from .scenarios import Scenario, load_scenarios
from .script import OperatorScript, choose_roles


@dataclass(frozen=True)
class WorldConfig:
    """One simulated run: the cell, the operator, the arm's pace (1 = real time, 0 = as fast as the
    CPU goes)."""

    cell: CellConfig = field(default_factory=CellConfig)
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    realtime: float = 0.0


class SimWorld:
    """The cell laid out by ``seed``, the operator and their script for ``scenario``, and the arm."""

    def __init__(self, scenario: Scenario, seed: int, config: WorldConfig | None = None):
        from ..robots.sim import SimRobot

        self.config = config or WorldConfig()
        self.scenario, self.seed = scenario, seed
        self.cell = SimCell(self.config.cell, seed)
        try:
            rng = np.random.default_rng([seed, sum(map(ord, scenario.name))])
            self.operator = SimulatedOperator(self.config.cell.T_base_cam, rng, self.config.operator)
            self.roles = choose_roles(scenario, self.cell, rng)
            #: The cell's arm: the robot when robot = "sim"; otherwise it stays home and its links
            #: are still filtered out of the camera's view.
            self.arm = SimRobot(self.cell, realtime=self.config.realtime)
            self.arm.connect()
            self.script = OperatorScript(self.cell, scenario, self.operator, self.roles, arm=self.arm)
        except BaseException:
            self.cell.close()
            raise

    @classmethod
    def from_cell(cls, cell_file) -> SimWorld:
        """The world a cell file's ``[sim]`` table describes (seed, scenario, operator's aim error,
        the arm's pace)."""
        sim = cell_file.sim
        scenarios = load_scenarios(sim.scenarios_file)
        if sim.scenario not in scenarios:
            raise ConfigError(f"{cell_file.source}: sim.scenario: unknown scenario {sim.scenario!r}; "
                              f"known: {', '.join(scenarios)}")
        config = WorldConfig(CellConfig(home_tcp=cell_file.home_tcp), OperatorConfig(sigma_deg=sim.sigma_deg),
                             sim.realtime)
        return cls(scenarios[sim.scenario], sim.seed, config)

    def close(self) -> None:
        self.arm.disconnect()
        self.cell.close()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
