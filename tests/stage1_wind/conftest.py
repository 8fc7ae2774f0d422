"""Fixtures of the stage 1 wind tests: small scenario files and grids."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

SMALL_ROOM = """
[environment]
cell_size = 0.1
free_point = [0.5, 0.5, 0.5]
voxelization = "solid"

[environment.scene]
size = [2.0, 1.0, 1.0]
wall_thickness = 0.2
{doors}

[wind]
{wind}
"""

INLET_DOOR = """
[[environment.scene.doors]]
min = [0.0, 0.2, 0.0]
max = [0.0, 0.8, 0.8]
role = "inlet"
"""

OUTLET_DOOR = """
[[environment.scene.doors]]
min = [2.0, 0.2, 0.0]
max = [2.0, 0.8, 0.8]
role = "outlet"
"""


@pytest.fixture
def write_scenario(tmp_path: Path):
    """``write_scenario(wind_toml, doors=("inlet", "outlet"), name) -> Path`` of a 2 x 1 x 1 m room
    with 0.2 m walls, an inlet door in the x = 0 wall and an outlet door in the x = 2 wall."""

    def make(wind: str, doors: tuple[str, ...] = ("inlet", "outlet"), name: str = "small.toml") -> Path:
        door_text = "".join({"inlet": INLET_DOOR, "outlet": OUTLET_DOOR}[d] for d in doors)
        path = tmp_path / name
        path.write_text(SMALL_ROOM.format(doors=door_text, wind=textwrap.dedent(wind)))
        return path

    return make
