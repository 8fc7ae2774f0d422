"""CLI command: ``plumebench scene SCENARIO -o scene.stl`` (procedural scene -> STL)."""

from __future__ import annotations

import click

from plumebench.errors import ConfigError


@click.command("scene")
@click.argument("scenario")
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False),
              help="STL file to write (binary STL, metres).")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
def scene_command(scenario: str, output: str, force: bool) -> None:
    """Export a scenario's procedural [environment.scene] as an STL mesh.

    The mesh is the solid part (walls with the doors cut out, boxes, interior walls), built
    with manifold3d CSG; open it in any CAD or mesh viewer.
    """
    from plumebench.scenario import load_scenario
    from plumebench.stage1_wind.scene import export_scene_stl, scene_layout

    loaded = load_scenario(scenario)
    if loaded.environment.scene is None:
        raise ConfigError(f"{loaded.path}: environment.scene: this scenario uses STL models, "
                          f"not a procedural scene; there is nothing to export")
    layout = scene_layout(loaded.environment.scene, str(loaded.path))
    n = export_scene_stl(layout, output, force)
    click.echo(f"wrote {output} ({n} triangles)")


COMMANDS: list = [scene_command]
