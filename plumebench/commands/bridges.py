"""CLI commands that write other tools' formats: ``export-vtk`` (ParaView) and
``export-gaden`` (a GADEN 3.0 result folder)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("export-vtk")
@click.argument("source", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help=".vtkhdf file to write (ParaView >= 5.12 opens it)")
@click.option("--stride", type=int, default=1, show_default=True,
              help="plume files: export every N-th snapshot")
@click.option("--cutoff", type=float, default=3.0, show_default=True, help="filament cutoff [sigma]")
@click.option("--force", is_flag=True, help="overwrite the output")
def export_vtk_command(source: Path, output: Path, stride: int, cutoff: float, force: bool) -> None:
    """A wind.h5 or plume.h5 -> temporal VTKHDF ImageData: occupancy, wind velocity [m/s] and
    (plume files) concentration [ppm] per snapshot, one cell per voxel."""
    from plumebench.interop.vtkhdf import export_vtkhdf
    from plumebench.stage2_dispersion.concentration import concentration_on_grid

    res = export_vtkhdf(source, output, stride, cutoff, force=force, progress=None, kernel=concentration_on_grid)
    n, times = res["steps"], res["times"]
    span = f"at {times[0]:g} s" if n == 1 else f"{times[0]:g} to {times[-1]:g} s"
    click.echo(f"wrote {output}: {res['kind']} file, {n} time step{'s' if n != 1 else ''} ({span}), "
               f"cell arrays {', '.join(res['arrays'])}")


@click.command("export-gaden")
@click.argument("plume", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="folder to create (a GADEN 3.0 environment configuration)")
@click.option("--simulation", default="sim1", show_default=True, help="name of the simulations/<NAME> folder")
@click.option("--force", is_flag=True, help="replace an existing output folder")
def export_gaden_command(plume: Path, output: Path, simulation: str, force: bool) -> None:
    """A plume.h5 -> GADEN 3.0 files: OccupancyGrid3D.csv, wind/wind_iteration_<i>,
    simulations/<NAME>/sim.yaml and result/iteration_<k> (one per snapshot)."""
    from plumebench.interop.gaden_export import export_gaden

    res = export_gaden(plume, output, simulation, force=force, progress=None)
    click.echo(f"wrote {output}: {res['snapshots']} snapshots in {res['result_dir']}, "
               f"{res['wind_frames']} wind frame(s), OccupancyGrid3D.csv")


COMMANDS: list = [export_vtk_command, export_gaden_command]
