"""The OpenFOAM mesh of a voxel grid: one hexahedral cell per open voxel, exact import.

:func:`plan_mesh` decides, in Python, which voxels become cells and which boundary faces
become inlet/outlet patches (the same openings as the potential flow: faces of inlet/outlet
regions on the grid box that open into the domain, see
:mod:`plumebench.stage1_wind.potential_flow`).  :func:`build_mesh` then runs

1. ``blockMesh``: one block over the whole grid box, ``cell_size`` cells, all six sides in
   the wall patch ``walls`` (cell ``(i, j, k)`` gets label ``i + nx (j + ny k)``);
2. ``topoSet``: for every opening side of every inlet/outlet region, the faces of its cells
   (cell sets written by us) that lie on ``walls`` with that side's outward normal;
3. ``createPatch``: those face sets become patches ``inlet<n>`` and ``outlets``;
4. ``subsetMesh``: keeps the open voxels connected to an inlet; the faces they share with
   removed (solid) voxels join ``walls``.

The kept cells keep their relative order, so OpenFOAM cell ``c`` is the ``c``-th kept voxel
in blockMesh order (``x`` fastest); :func:`check_cell_centres` verifies it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from plumebench.errors import ConfigError, PlumebenchError
from plumebench.formats.grid import OBSTACLE, Grid

from .foamfile import write_cell_set, write_dict
from .tools import run_tool
from ..potential_flow import _boundary_face_masks, _filter_inward, require_inlet_and_outlet

_SIX = ndimage.generate_binary_structure(3, 1)
DEFAULT_MAX_CFD_CELLS = 3_000_000


@dataclass
class Opening:
    """One inlet region or all outlet regions: the patch and its boundary faces.

    Attributes
    ----------
    name : str
        Patch name (``inlet0``, ``inlet1``, ..., ``outlets``).
    sides : dict
        ``(axis, side) -> (n, 3) voxel indices`` whose face on that side of the box is in the
        patch (side 0 = low, 1 = high).
    area : float
        Patch area [m^2].
    hydraulic_diameter : float
        ``4 area / perimeter`` [m] of the opening.
    first_cell : tuple
        A voxel of the region (for messages).
    """

    name: str
    sides: dict = field(default_factory=dict)
    area: float = 0.0
    hydraulic_diameter: float = 0.0
    first_cell: tuple = ()

    @property
    def n_faces(self) -> int:
        return int(sum(len(v) for v in self.sides.values()))


@dataclass
class MeshPlan:
    """What :func:`build_mesh` will make of a grid.

    Attributes
    ----------
    grid : Grid
    fluid : (nx, ny, nz) bool
        Voxels that become cells.
    inlets : list of Opening
        One per inlet region, in ``scipy.ndimage.label`` order (C order of their first voxel).
    outlets : Opening
        All outlet openings.
    """

    grid: Grid
    fluid: np.ndarray
    inlets: list
    outlets: Opening

    @property
    def n_cells(self) -> int:
        return int(self.fluid.sum())

    def cell_order(self) -> np.ndarray:
        """Flat C-order voxel index of every OpenFOAM cell, in OpenFOAM's cell order."""
        nx, ny, nz = self.grid.shape
        fortran = np.flatnonzero(self.fluid.ravel(order="F"))          # blockMesh order, x fastest
        i = fortran % nx
        j = (fortran // nx) % ny
        k = fortran // (nx * ny)
        return (i * ny + j) * nz + k


def _perimeter(cells_2d: np.ndarray) -> int:
    """Edges on the outline of a set of unit squares (a 2-D boolean mask)."""
    padded = np.pad(cells_2d, 1)
    return int(np.abs(np.diff(padded.astype(np.int8), axis=0)).sum()
               + np.abs(np.diff(padded.astype(np.int8), axis=1)).sum())


def _opening(name: str, faces, h: float) -> Opening:
    op = Opening(name)
    perimeter = 0
    for a, (lo, hi) in enumerate(faces):
        for side, mask in enumerate((lo, hi)):
            if mask.any():
                op.sides[(a, side)] = np.argwhere(mask)
                perimeter += _perimeter(mask.any(axis=a))
    op.area = op.n_faces * h * h
    op.hydraulic_diameter = 4.0 * op.area / max(perimeter * h, 1e-300)
    if op.sides:
        op.first_cell = tuple(int(v) for v in next(iter(op.sides.values()))[0])
    return op


def plan_mesh(grid: Grid, occupancy: np.ndarray, where: str = "wind",
              max_cells: int = DEFAULT_MAX_CFD_CELLS) -> MeshPlan:
    """Cells and inlet/outlet patches of the CFD mesh of a labelled grid.

    Parameters
    ----------
    grid : Grid
    occupancy : (nx, ny, nz) uint8
        Labels (0 free, 1 obstacle, 2 outlet, 3 inlet).
    where : str
        Prefix of error messages.
    max_cells : int
        Largest mesh allowed (cells).

    Raises
    ------
    ConfigError
        No inlet, no outlet, an inlet or outlet region without an opening on the grid box,
        an inlet not connected to an outlet, a mesh larger than ``max_cells``.
    """
    occ = np.asarray(occupancy)
    h = grid.cell_size
    open_cells = occ != OBSTACLE
    inlet, outlet = require_inlet_and_outlet(occ, where, "cfd wind")
    comp, _ = ndimage.label(open_cells, structure=_SIX)
    out_faces = _filter_inward(_boundary_face_masks(outlet), outlet, open_cells)
    outlets = _opening("outlets", out_faces, h)
    drained = set()
    for idx in outlets.sides.values():
        drained.update(np.unique(comp[tuple(idx.T)]).tolist())
    in_labels, n_in = ndimage.label(inlet, structure=_SIX)
    inlets = []
    for lab in range(1, n_in + 1):
        region = in_labels == lab
        op = _opening(f"inlet{lab - 1}", _filter_inward(_boundary_face_masks(region), inlet, open_cells), h)
        i, j, k = np.argwhere(region)[0]
        if not op.sides:
            raise ConfigError(f"{where}: cfd wind: the inlet at cell ({i}, {j}, {k}) has no face on the grid box "
                              f"that opens into the domain (CFD inlets must lie on the domain boundary)")
        if comp[i, j, k] not in drained:
            raise ConfigError(f"{where}: cfd wind: the inlet at cell ({i}, {j}, {k}) is not connected to any "
                              f"outlet through free cells")
        op.first_cell = (int(i), int(j), int(k))
        inlets.append(op)
    fed = np.unique([comp[op.first_cell] for op in inlets])
    fluid = np.isin(comp, fed) & open_cells
    # outlet openings of regions no inlet reaches carry no flow: drop them with their cells
    for key, idx in list(outlets.sides.items()):
        keep = fluid[tuple(idx.T)]
        outlets.sides[key] = idx[keep]
        if not keep.any():
            del outlets.sides[key]
    n = int(fluid.sum())
    if n > max_cells:
        raise ConfigError(f"{where}: cfd wind: the mesh would have {n} cells (one per open voxel), more than "
                          f"max_cells = {max_cells}; use a coarser environment.cell_size or raise wind.max_cells")
    return MeshPlan(grid, fluid, inlets, outlets)


_NORMALS = {(a, s): tuple((1 if s else -1) if b == a else 0 for b in range(3)) for a in range(3) for s in (0, 1)}


def _block_mesh_dict(grid: Grid) -> str:
    x0, y0, z0 = grid.origin
    x1, y1, z1 = grid.upper
    nx, ny, nz = grid.shape
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    verts = "\n".join(f"    ({float(a)!r} {float(b)!r} {float(c)!r})" for a, b, c in v)
    return (f"convertToMeters 1;\n\nvertices\n(\n{verts}\n);\n\n"
            f"blocks\n(\n    hex (0 1 2 3 4 5 6 7) ({nx} {ny} {nz}) simpleGrading (1 1 1)\n);\n\n"
            "edges\n(\n);\n\n"
            "boundary\n(\n    walls\n    {\n        type wall;\n        faces\n        (\n"
            "            (0 4 7 3)\n            (1 2 6 5)\n            (0 1 5 4)\n            (3 7 6 2)\n"
            "            (0 3 2 1)\n            (4 5 6 7)\n        );\n    }\n);\n\nmergePatchPairs\n(\n);\n")


def _block_index(grid: Grid, ijk: np.ndarray) -> np.ndarray:
    nx, ny, _ = grid.shape
    return ijk[:, 0] + nx * (ijk[:, 1] + ny * ijk[:, 2])


def block_mesh_and_sets(foam, case: Path, plan: MeshPlan) -> None:
    """Run blockMesh on the grid box, then write the cell sets, topoSetDict and createPatchDict
    of ``plan`` (the sets go to ``constant/polyMesh/sets``, which blockMesh clears)."""
    system, sets = case / "system", case / "constant" / "polyMesh" / "sets"
    write_dict(system / "blockMeshDict", "dictionary", _block_mesh_dict(plan.grid), "system")
    run_tool(foam, ["blockMesh"], case)
    actions, patches = [], []
    for op in plan.inlets + [plan.outlets]:
        first = True
        for (a, s), idx in sorted(op.sides.items()):
            cells = f"{op.name}_{'xyz'[a]}{'-+'[s]}"
            write_cell_set(sets / cells, np.sort(_block_index(plan.grid, idx)))
            n = _NORMALS[(a, s)]
            actions += [
                f"    {{ name tmp; type faceSet; action new; source cellToFace; set {cells}; option all; }}",
                "    { name tmp; type faceSet; action subset; source patchToFace; patch walls; }",
                f"    {{ name tmp; type faceSet; action subset; source normalToFace; normal ({n[0]} {n[1]} {n[2]}); "
                f"cos 0.01; }}",
                f"    {{ name {op.name}; type faceSet; action {'new' if first else 'add'}; source faceToFace; "
                f"set tmp; }}",
            ]
            first = False
        patches.append(f"    {{ name {op.name}; patchInfo {{ type patch; }} constructFrom set; set {op.name}; }}")
    write_dict(system / "topoSetDict", "dictionary", "actions\n(\n" + "\n".join(actions) + "\n);\n", "system")
    write_dict(system / "createPatchDict", "dictionary",
               "pointSync false;\n\npatches\n(\n" + "\n".join(patches) + "\n);\n", "system")


def build_mesh(foam, case: Path, plan: MeshPlan) -> None:
    """Run blockMesh, topoSet, createPatch and subsetMesh in ``case`` (see the module doc)."""
    block_mesh_and_sets(foam, case, plan)
    run_tool(foam, ["topoSet"], case)
    run_tool(foam, ["createPatch", "-overwrite"], case)   # clears polyMesh/sets
    write_cell_set(case / "constant" / "polyMesh" / "sets" / "fluid", np.flatnonzero(plan.fluid.ravel(order="F")))
    run_tool(foam, ["subsetMesh", "fluid", "-patch", "walls", "-overwrite"], case)
    check_patch_sizes(case, plan)


def read_patch_sizes(case: Path) -> dict[str, int]:
    """``nFaces`` of every patch in ``constant/polyMesh/boundary``."""
    import re

    text = (case / "constant" / "polyMesh" / "boundary").read_text()
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"(\w+)\s*\{[^}]*?nFaces\s+(\d+);", text)}


def check_patch_sizes(case: Path, plan: MeshPlan) -> None:
    """Every inlet/outlet patch has exactly the planned number of faces."""
    sizes = read_patch_sizes(case)
    for op in plan.inlets + [plan.outlets]:
        if sizes.get(op.name) != op.n_faces:
            raise PlumebenchError(f"{case}: mesh patch {op.name} has {sizes.get(op.name)} faces, expected "
                                  f"{op.n_faces}; see {case}/log.topoSet")


def check_cell_centres(centres: np.ndarray, plan: MeshPlan, case: Path) -> None:
    """Cell ``c``'s centre is the centre of voxel ``cell_order()[c]`` (to 1e-6 of a cell)."""
    g = plan.grid
    ijk = np.stack(np.unravel_index(plan.cell_order(), g.shape), axis=1)
    expected = np.asarray(g.origin) + (ijk + 0.5) * g.cell_size
    if centres.shape != expected.shape or np.abs(centres - expected).max() > 1e-6 * g.cell_size:
        raise PlumebenchError(f"{case}: OpenFOAM cells do not match the voxels one to one (mesh tools changed "
                              f"the cell order?)")
