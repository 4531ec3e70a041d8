"""A lockstep run of the firmware node (in a thread) against the plant node on
python-can's in-process `virtual` bus, for tests that need the two nodes without any
kernel CAN."""

from __future__ import annotations

import threading

import can

from firmware.board import Board
from firmware.process import FirmwareNode
from plant_sim.params import load_params
from plant_sim.plant import Plant
from plant_sim.process import PlantNode
from plant_sim.scenario import Scenario


def lockstep(
    fw_bus: can.BusABC,
    plant_bus: can.BusABC,
    sc: Scenario,
    board: Board,
    controller: str,
    truth_period_s: float | None = None,
) -> tuple[PlantNode, FirmwareNode]:
    """One run to standstill (its PlantTruthStop sent, as the plant process sends it);
    both nodes ran clean: no missed command, nothing rejected."""
    fw = FirmwareNode(fw_bus, board, controller)
    thread = threading.Thread(target=fw.run_lockstep, daemon=True)
    thread.start()
    node = PlantNode(plant_bus, Plant(load_params(sc.wagon), sc), truth_period_s=truth_period_s)
    node.run_lockstep()
    if node.plant.stopped:
        node.publish_stop()
    fw.stop = True
    thread.join(5)
    assert not thread.is_alive()
    assert node.missed_commands == 0 and node.rejected == {} and fw.rejected == {}
    return node, fw
